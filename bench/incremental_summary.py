"""Summary of one or more `bench/incremental.sh` output folders (stdlib only).

    python3 bench/incremental_summary.py OUT [OUT...]

Per folder: the fallbacks by reason and the image shifts of the camera check (from the
change reports `glint reason --candidates` stores in OUT/candidates/*_incremental.json), with
the length and gain score (`ImageShift::gain_z`) of every shift longer than 2 px. Over all
folders: precision / recall pooled from `glint eval`'s per-part counts (OUT/eval_*.json) and
the time per update weighted by updates (from the `incremental:` line of OUT/timing.txt).
"""
import collections
import glob
import json
import math
import os
import re
import sys

SHIFT_LIMIT_PX = 2.0  # mopr::incremental::DEFAULT_CAMERA_SHIFT_PX
TIMING = re.compile(r"incremental: (\d+) updates .*?([\d.]+) s per update.*?full on the same images ([\d.]+) s")


def gain_z(s):
    n = max(s["edge_pixels"], 1)
    p = s["agreement_unshifted"]
    return (s["agreement"] - p) / math.sqrt(max(p * (1 - p), 1 / n) / n)


def main(dirs):
    pooled = {v: [0, 0, 0, 0] for v in ("full", "incremental")}
    updates = inc_s = full_s = 0.0
    for d in dirs:
        reasons, shifts, long_shifts = collections.Counter(), collections.Counter(), []
        for f in sorted(glob.glob(os.path.join(d, "candidates", "*_incremental.json"))):
            c = json.load(open(f)).get("changes")
            if not c:
                continue
            fb = c.get("fallback")
            if fb is not None:
                reasons[fb["reason"] if isinstance(fb, dict) else fb] += 1
            s = c.get("image_shift")
            if s:
                shifts[(s["dx_px"], s["dy_px"])] += 1
                if math.hypot(s["dx_px"], s["dy_px"]) > SHIFT_LIMIT_PX:
                    long_shifts.append((round(math.hypot(s["dx_px"], s["dy_px"]), 2), round(gain_z(s), 2)))
        n = sum(shifts.values())
        print(f"{d}: {n} updates with a shift, fallbacks {dict(reasons)}")
        print(f"  shifts {shifts.most_common(6)}; longer than {SHIFT_LIMIT_PX} px (length, z): {sorted(long_shifts)}")
        for v, acc in pooled.items():
            for x in json.load(open(os.path.join(d, f"eval_{v}.json")))["per_object"].values():
                acc[0] += x["n_correct"]
                acc[1] += x["n_est"] - x.get("n_ignored", 0)
                acc[2] += x["n_found"]
                acc[3] += x["n_gt"]
        m = TIMING.search(open(os.path.join(d, "timing.txt")).read())
        if m:
            k = int(m.group(1))
            updates += k
            inc_s += k * float(m.group(2))
            full_s += k * float(m.group(3))
    for v, (c, e, f, g) in pooled.items():
        print(f"pooled {v}: precision {100 * c / e:.1f} ({c}/{e}), recall {100 * f / g:.1f} ({f}/{g})")
    if updates:
        print(f"pooled: {updates:.0f} updates, {inc_s / updates:.3f} s per update, "
              f"full {full_s / updates:.3f} s: {full_s / inc_s:.1f}x")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
