#!/usr/bin/env python3
"""glint ICP vs Open3D `registration_icp` (point-to-plane) on identical data.

Usage (from the repository root):

    python3 bench/icp_vs_open3d.py            # runs `cargo bench --bench icp`, then Open3D
    python3 bench/icp_vs_open3d.py --no-cargo # reuse the last bench run's data and timings

1. `cargo bench --bench icp` writes the clouds, target normals, start poses, ground truth and
   glint's own final errors to $GLINT_ICP_BENCH_DIR (default target/icp_bench) and its
   timings to target/criterion/.
2. This script installs open3d into the repo's .venv if it is missing (benchmark only; CI
   never installs it), runs Open3D's `registration_icp` with
   `TransformationEstimationPointToPlane` on the same points, the same normals, the same
   maximum correspondence distance and the same convergence criteria, once with Open3D's
   default thread count and once with OMP_NUM_THREADS=1, and prints time per ICP, final
   errors and the ratio Open3D / glint.

Open3D builds its kd-tree inside every `registration_icp` call; glint builds it once per
target (the MoPR use). Both numbers are printed: Open3D as called, and Open3D minus its
measured `KDTreeFlann` build time.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV_PY = ROOT / ".venv" / "bin" / "python"


def ensure_open3d() -> str:
    """Returns the python that has open3d, installing it into .venv if needed."""
    py = str(VENV_PY) if VENV_PY.exists() else sys.executable
    probe = subprocess.run([py, "-c", "import open3d"], capture_output=True)
    if probe.returncode == 0:
        return py
    if not VENV_PY.exists():
        subprocess.run([sys.executable, "-m", "venv", str(ROOT / ".venv")], check=True)
        py = str(VENV_PY)
    print(f"installing open3d into {py} ...", file=sys.stderr)
    inst = subprocess.run([py, "-m", "pip", "install", "--quiet", "open3d", "numpy"])
    if inst.returncode != 0:
        ver = subprocess.run([py, "-V"], capture_output=True, text=True).stdout.strip()
        sys.exit(f"open3d could not be installed for {ver}; no comparison possible")
    probe = subprocess.run([py, "-c", "import open3d"], capture_output=True, text=True)
    if probe.returncode != 0:
        # The wheel links libusb-1.0 and libgomp (Debian: apt-get install libusb-1.0-0 libgomp1).
        sys.exit(f"open3d is installed but does not import:\n{probe.stderr}")
    return py


def criterion_mean_s(group: str, name: str) -> float:
    est = ROOT / "target" / "criterion" / group / name / "new" / "estimates.json"
    target_dir = os.environ.get("CARGO_TARGET_DIR")
    if target_dir:
        alt = Path(target_dir) / "criterion" / group / name / "new" / "estimates.json"
        if alt.exists():
            est = alt
    with open(est) as f:
        return json.load(f)["mean"]["point_estimate"] * 1e-9


WORKER = r'''
import json, sys, time, statistics
import numpy as np
import open3d as o3d

d, prefix, repeats = sys.argv[1], sys.argv[2], int(sys.argv[3])
def load(name, cols):
    return np.fromfile(f"{d}/{prefix}_{name}.f64", dtype="<f8").reshape(-1, cols)
tp, tn, src = load("target_points", 3), load("target_normals", 3), load("source", 3)
inits = load("inits", 16).reshape(-1, 4, 4)
gt = load("gt", 16).reshape(4, 4)
cfg = json.load(open(f"{d}/{prefix}_rust.json"))
target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tp))
target.normals = o3d.utility.Vector3dVector(tn)
source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
crit = o3d.pipelines.registration.ICPConvergenceCriteria(
    relative_fitness=cfg["relative_fitness"], relative_rmse=cfg["relative_rmse"],
    max_iteration=cfg["max_iterations"])
est = o3d.pipelines.registration.TransformationEstimationPointToPlane()
dist = cfg["max_correspondence_distance_m"]

def rot_err_deg(a, b):
    c = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))

results, times = [], []
for rep in range(repeats):
    t0 = time.perf_counter()
    out = [o3d.pipelines.registration.registration_icp(source, target, dist, init, est, crit)
           for init in inits]
    times.append((time.perf_counter() - t0) / len(inits))
for r in out:
    T = np.asarray(r.transformation)
    results.append({"rot_err_deg": rot_err_deg(T, gt),
                    "trans_err_mm": float(np.linalg.norm(T[:3, 3] - gt[:3, 3]) * 1e3),
                    "fitness": r.fitness, "inlier_rmse_m": r.inlier_rmse})
tree_times = []
for rep in range(repeats):
    t0 = time.perf_counter()
    o3d.geometry.KDTreeFlann(target)
    tree_times.append(time.perf_counter() - t0)
print(json.dumps({"time_per_icp_s": statistics.median(times),
                  "tree_build_s": statistics.median(tree_times), "results": results}))
'''


def run_open3d(py: str, data_dir: Path, prefix: str, repeats: int, threads: int | None):
    env = dict(os.environ)
    if threads is not None:
        env["OMP_NUM_THREADS"] = str(threads)
    out = subprocess.run([py, "-c", WORKER, str(data_dir), prefix, str(repeats)],
                         capture_output=True, text=True, env=env)
    if out.returncode != 0:
        sys.exit(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


def summarize(results):
    keys = ["rot_err_deg", "trans_err_mm", "fitness", "inlier_rmse_m"]
    return {k: (statistics.mean(r[k] for r in results), max(r[k] for r in results))
            for k in keys}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-cargo", action="store_true", help="reuse the last bench run")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    data_dir = Path(os.environ.get("GLINT_ICP_BENCH_DIR", ROOT / "target" / "icp_bench"))
    if not args.no_cargo:
        env = dict(os.environ, GLINT_ICP_BENCH_DIR=str(data_dir))
        subprocess.run(["cargo", "bench", "--bench", "icp"], cwd=ROOT, env=env, check=True)
    py = ensure_open3d()
    ver = subprocess.run([py, "-c", "import open3d; print(open3d.__version__)"],
                         capture_output=True, text=True).stdout.strip()
    print(f"Open3D {ver}, {os.cpu_count()} CPUs")

    cases = [
        # prefix, criterion group, single-thread bench, default bench, ICPs per bench iteration
        ("p2plane_10k", "icp_p2plane_10k", "single_thread", "default", 1),
        ("mopr_100x500", "icp_mopr_100x500", "serial", "parallel_candidates", 100),
    ]
    for prefix, group, single, default, per_iter in cases:
        rust = json.load(open(data_dir / f"{prefix}_rust.json"))["results"]
        g1 = criterion_mean_s(group, single) / per_iter
        gd = criterion_mean_s(group, default) / per_iter
        o1 = run_open3d(py, data_dir, prefix, args.repeats, threads=1)
        od = run_open3d(py, data_dir, prefix, args.repeats, threads=None)
        print(f"\n== {prefix}: {len(rust)} ICP(s) ==")
        for label, res in [("glint", rust), ("open3d", od["results"])]:
            s = summarize(res)
            print(f"  {label:7s} error: rot {s['rot_err_deg'][0]:.4f}° (max {s['rot_err_deg'][1]:.4f}), "
                  f"trans {s['trans_err_mm'][0]:.4f} mm (max {s['trans_err_mm'][1]:.4f}), "
                  f"fitness {s['fitness'][0]:.4f}, rmse {s['inlier_rmse_m'][0] * 1e3:.4f} mm")
        its = [r["iterations"] for r in rust]
        print(f"  glint iterations: mean {statistics.mean(its):.1f}, max {max(its)}")
        for label, g, o in [("1 thread", g1, o1), ("default threads", gd, od)]:
            no_tree = o["time_per_icp_s"] - o["tree_build_s"]
            print(f"  {label:16s} glint {g * 1e3:8.3f} ms/ICP | open3d {o['time_per_icp_s'] * 1e3:8.3f} "
                  f"ms/ICP (without its kd-tree build {no_tree * 1e3:8.3f}) | ratio "
                  f"{o['time_per_icp_s'] / g:5.2f}x ({no_tree / g:5.2f}x without tree build)")


if __name__ == "__main__":
    main()
