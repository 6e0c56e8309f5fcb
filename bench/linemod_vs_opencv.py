"""LINE-2D speed: glint (benches/linemod.rs, criterion) vs OpenCV cv2.linemod, same data.

Usage: python bench/linemod_vs_opencv.py [--counts 100,1000,5000] [--repeats 5] [--data-dir D]
Generates (seeded) one 1280x720 scene and N template views (shapes with per-channel colours
and noise; kept in --data-dir for reuse), runs `cargo bench --bench linemod` on the files
(GLINT_LINEMOD_BENCH_DIR) with rayon's default threads and with RAYON_NUM_THREADS=1, times
OpenCV getDefaultLINE().match([scene], 80) (preprocessing included) with its default threads
and with 1, and prints the 1-thread and all-thread ratios. It checks both libraries found the
same matches: the same set of distinct (template, x, y, similarity) (OpenCV may list one
twice, its std::unique only drops adjacent repeats); the exit status is 1 if they differ.
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
THRESHOLD = 80.0


def random_shape(rng, canvas, cx, cy, scale, colour):
    kind = rng.integers(0, 3)
    if kind == 0:
        axes = (int(scale * rng.uniform(0.5, 1.0)), int(scale * rng.uniform(0.3, 0.8)))
        cv2.ellipse(canvas, (int(cx), int(cy)), axes, float(rng.uniform(0, 180)), 0, 360, colour, -1)
    else:
        n = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = scale * rng.uniform(0.5, 1.0, n)
        pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(canvas, [pts], colour)


def generate(d, n_templates, seed=7):
    rng = np.random.default_rng(seed)
    shapes = []
    for k in range(n_templates):
        img = np.full((128, 128, 3), (40, 50, 60), np.uint8)
        mask = np.zeros((128, 128), np.uint8)
        random_shape(rng, mask, 64, 64, 50, 255)
        img[mask > 0] = rng.integers(90, 255, 3).astype(np.uint8)
        noise = rng.normal(0, 3, img.shape)
        img = np.clip(img + noise, 0, 255).astype(np.uint8)
        cv2.imwrite(os.path.join(d, f"templ_{k}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        cv2.imwrite(os.path.join(d, f"mask_{k}.png"), mask)
        shapes.append((img, mask))
    scene = np.full((720, 1280, 3), (40, 50, 60), np.uint8)
    # Clutter, then 20 template views pasted at random places.
    for _ in range(60):
        random_shape(rng, scene, rng.uniform(0, 1280), rng.uniform(0, 720), rng.uniform(10, 40),
                     tuple(int(c) for c in rng.integers(0, 255, 3)))
    for _ in range(20):
        k = int(rng.integers(0, n_templates))
        x, y = int(rng.integers(0, 1280 - 128)), int(rng.integers(0, 720 - 128))
        img, mask = shapes[k]
        roi = scene[y:y + 128, x:x + 128]
        roi[mask > 0] = img[mask > 0]
    scene = np.clip(scene + rng.normal(0, 3, scene.shape), 0, 255).astype(np.uint8)
    cv2.imwrite(os.path.join(d, "scene.png"), cv2.cvtColor(scene, cv2.COLOR_RGB2BGR))


def time_opencv(d, counts, repeats):
    """One OpenCV detector; templates are added in file order and at each count the median
    time of match([scene], THRESHOLD) is taken with OpenCV's default threads and with 1.
    Returns {n: ({threads: seconds}, accepted, matches)} (matches as [file index, x, y, s])."""
    rgb = lambda p: cv2.cvtColor(cv2.imread(os.path.join(d, p)), cv2.COLOR_BGR2RGB)
    det = cv2.linemod.getDefaultLINE()
    scene = rgb("scene.png")
    default_threads = cv2.getNumThreads()
    ok, out = [], {}
    for n in sorted(counts):
        while len(ok) < n:
            k = len(ok)
            mask = cv2.imread(os.path.join(d, f"mask_{k}.png"), cv2.IMREAD_GRAYSCALE)
            tid, _ = det.addTemplate([rgb(f"templ_{k}.png")], "obj", mask)
            ok.append(tid >= 0)
        times = {}
        for threads in [default_threads, 1]:
            cv2.setNumThreads(threads)
            runs, cpu = [], []
            for _ in range(repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                matches, _ = det.match([scene], THRESHOLD)
                runs.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            times[threads] = float(np.median(runs))
            if threads == 1:
                times["cpu"] = float(np.median(cpu))
        cv2.setNumThreads(default_threads)
        # OpenCV template ids count only accepted templates; map back to file indices.
        index = [k for k in range(n) if ok[k]]
        ms = [[index[m.template_id], m.x, m.y, float(m.similarity)] for m in matches]
        out[n] = (times, sum(ok), ms)
    return out


def criterion_mean_s(name):
    path = os.path.join(ROOT, "target", "criterion", "linemod", name, "new", "estimates.json")
    with open(path) as f:
        return json.load(f)["mean"]["point_estimate"] * 1e-9


def ensure_data(d, n):
    """Generates the scene and n templates into d unless a previous run left at least n."""
    marker = os.path.join(d, "count.txt")
    if os.path.exists(marker):
        with open(marker) as f:
            if int(f.read().strip() or 0) >= n:
                return
    os.makedirs(d, exist_ok=True)
    generate(d, n)
    with open(marker, "w") as f:
        f.write(str(n))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--counts", default="100,1000,5000")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--data-dir", default=None,
                    help="where the generated images go (reused if already generated)")
    args = ap.parse_args()
    counts = [int(c) for c in args.counts.split(",")]
    d = args.data_dir or tempfile.mkdtemp(prefix="glint_linemod_bench_")
    ensure_data(d, max(counts))
    env = dict(os.environ, GLINT_LINEMOD_BENCH_DIR=d, GLINT_LINEMOD_BENCH_COUNTS=args.counts)
    threads_all = os.cpu_count()
    for threads in ["default", "1"]:
        e = dict(env, GLINT_LINEMOD_BENCH_TAG=f"t{threads}")
        if threads != "default":
            e["RAYON_NUM_THREADS"] = threads
        subprocess.run(["cargo", "bench", "--bench", "linemod", "--", "--noplot", "detect"],
                       cwd=ROOT, env=e, check=True)
    # CPU seconds of glint with 1 thread (the benchmark's profiling mode), to compare with
    # OpenCV's process CPU time: on a loaded machine wall time also counts scheduler waits.
    prof = subprocess.run(["cargo", "bench", "--bench", "linemod"], cwd=ROOT,
                          env=dict(env, RAYON_NUM_THREADS="1",
                                   GLINT_LINEMOD_PROFILE=str(args.repeats)),
                          check=True, capture_output=True, text=True).stdout
    rs_cpu = {}
    for line in prof.splitlines():
        m = re.match(r"n (\d+): prepare .* \(cpu ([\d.]+)\), match .* \(cpu ([\d.]+)\)", line)
        if m:
            rs_cpu.setdefault(int(m.group(1)), []).append(float(m.group(2)) + float(m.group(3)))
    cv = time_opencv(d, counts, args.repeats)
    cv_default = cv2.getNumThreads()
    print(f"\nLINE-2D detect (prepare + match), 1280x720 scene, threshold {THRESHOLD}, data in {d}")
    print(f"ratio = OpenCV time / glint time (> 1: glint faster). 1 thread: OpenCV"
          f" setNumThreads(1) vs glint RAYON_NUM_THREADS=1; all: OpenCV {cv_default} threads vs"
          f" glint rayon default ({threads_all} CPUs)")
    print(f"{'templates':>9} {'cv 1t s':>9} {'glint 1t s':>10} {'ratio 1t':>8} {'cv all s':>9}"
          f" {'glint all s':>11} {'ratio all':>9} {'cv 1t cpu':>9} {'glint 1t cpu':>12}"
          f" {'cpu ratio':>9}  matches")
    all_equal = True
    for n in counts:
        times, n_ok, cv_matches = cv[n]
        t_cv1, t_cv = times[1], times[cv_default]
        t_rs = criterion_mean_s(f"detect_{n}_tdefault")
        t_rs1 = criterion_mean_s(f"detect_{n}_t1")
        rs_cpu_n = float(np.median(rs_cpu[n]))
        with open(os.path.join(d, f"glint_matches_{n}.json")) as f:
            rs_matches = json.load(f)
        key = lambda m: (int(m[0]), int(m[1]), int(m[2]), round(float(m[3]), 3))
        cv_set = {key(m) for m in cv_matches}
        rs_set = {key(m) for m in rs_matches}
        # OpenCV's std::unique only drops *adjacent* duplicates of its sort, so its list can
        # repeat a (template, x, y, similarity); glint drops those. Compare the sets.
        equal = cv_set == rs_set
        all_equal &= equal
        verdict = "EQUAL" if equal else (f"DIFFER: {len(cv_set - rs_set)} only OpenCV,"
                                         f" {len(rs_set - cv_set)} only glint")
        print(f"{n:>9} {t_cv1:>9.4f} {t_rs1:>10.4f} {t_cv1 / t_rs1:>8.2f} {t_cv:>9.4f}"
              f" {t_rs:>11.4f} {t_cv / t_rs:>9.2f} {times['cpu']:>9.4f} {rs_cpu_n:>12.4f}"
              f" {times['cpu'] / rs_cpu_n:>9.2f}  distinct (template, x, y, similarity)"
              f" {len(cv_set)}/{len(rs_set)} {verdict} (listed {len(cv_matches)}/{len(rs_matches)});"
              f" {n_ok} templates accepted")
    sys.stdout.flush()
    return 0 if all_equal else 1


if __name__ == "__main__":
    sys.exit(main())
