"""LINE-2D speed: glint (benches/linemod.rs, criterion) vs OpenCV cv2.linemod, same data.

Usage: python bench/linemod_vs_opencv.py [--counts 100,1000] [--repeats 5]
Generates (seeded) one 1280x720 scene and N template views (shapes with per-channel colours
and noise), times OpenCV getDefaultLINE().match([scene], 80) (preprocessing included), then
runs `cargo bench --bench linemod` on the same files (GLINT_LINEMOD_BENCH_DIR) with rayon's
default threads and with RAYON_NUM_THREADS=1, reads criterion's estimates and prints the
ratios. It also checks both found the same matches (count, and top match per template).
"""
import argparse
import json
import os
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


def time_opencv(d, n, repeats):
    rgb = lambda p: cv2.cvtColor(cv2.imread(os.path.join(d, p)), cv2.COLOR_BGR2RGB)
    det = cv2.linemod.getDefaultLINE()
    ok = []
    for k in range(n):
        tid, _ = det.addTemplate([rgb(f"templ_{k}.png")], "obj",
                                 cv2.imread(os.path.join(d, f"mask_{k}.png"), cv2.IMREAD_GRAYSCALE))
        ok.append(tid >= 0)
    scene = rgb("scene.png")
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        matches, _ = det.match([scene], THRESHOLD)
        times.append(time.perf_counter() - t0)
    # OpenCV template ids count only accepted templates; map back to file indices.
    index = [k for k in range(n) if ok[k]]
    ms = [[index[m.template_id], m.x, m.y, float(m.similarity)] for m in matches]
    return float(np.median(times)), sum(ok), ms


def criterion_mean_s(name):
    path = os.path.join(ROOT, "target", "criterion", "linemod", name, "new", "estimates.json")
    with open(path) as f:
        return json.load(f)["mean"]["point_estimate"] * 1e-9


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--counts", default="100,1000")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    counts = [int(c) for c in args.counts.split(",")]
    d = tempfile.mkdtemp(prefix="glint_linemod_bench_")
    generate(d, max(counts))
    env = dict(os.environ, GLINT_LINEMOD_BENCH_DIR=d, GLINT_LINEMOD_BENCH_COUNTS=args.counts)
    for threads in ["default", "1"]:
        e = dict(env, GLINT_LINEMOD_BENCH_TAG=f"t{threads}")
        if threads != "default":
            e["RAYON_NUM_THREADS"] = threads
        subprocess.run(["cargo", "bench", "--bench", "linemod", "--", "--noplot", "detect"],
                       cwd=ROOT, env=e, check=True)
    print(f"\nLINE-2D, 1280x720 scene, threshold {THRESHOLD}, data in {d}")
    print(f"{'templates':>9} {'cv threads':>10} {'OpenCV s':>10} {'glint s':>9} {'glint 1t s':>10}"
          f" {'ratio':>6} {'ratio 1t':>8}  matches (cv/glint)")
    cv_default_threads = cv2.getNumThreads()
    for n in counts:
        for cv_threads in [cv_default_threads, 1]:
            cv2.setNumThreads(cv_threads)
            t_cv, n_ok, cv_matches = time_opencv(d, n, args.repeats)
            t_rs = criterion_mean_s(f"detect_{n}_tdefault")
            t_rs1 = criterion_mean_s(f"detect_{n}_t1")
            with open(os.path.join(d, f"glint_matches_{n}.json")) as f:
                rs_matches = json.load(f)
            same = 0
            tids = sorted({m[0] for m in cv_matches})
            for k in tids:
                a = next(m for m in cv_matches if m[0] == k)
                b = next((m for m in rs_matches if m[0] == k), None)
                if b and abs(a[1] - b[1]) <= 1 and abs(a[2] - b[2]) <= 1 and abs(a[3] - b[3]) <= 2:
                    same += 1
            # Distinct (template, x, y) placements found by both.
            cv_set = {tuple(m[:3]) for m in cv_matches}
            rs_set = {tuple(m[:3]) for m in rs_matches}
            print(f"{n:>9} {cv_threads:>10} {t_cv:>10.4f} {t_rs:>9.4f} {t_rs1:>10.4f} "
                  f"{t_cv / t_rs:>6.2f} {t_cv / t_rs1:>8.2f}  {len(cv_matches)}/{len(rs_matches)},"
                  f" distinct {len(cv_set)}/{len(rs_set)} common {len(cv_set & rs_set)},"
                  f" top match same for {same}/{len(tids)} templates ({n_ok} accepted)")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
