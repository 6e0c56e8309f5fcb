#!/usr/bin/env python3
"""glint BGMM vs scikit-learn BayesianGaussianMixture, same data, same initialization.

Runs `cargo bench --bench bgmm` (which writes the seeded data, glint's initial
responsibilities and iteration counts to $BGMM_BENCH_DIR), then times scikit-learn's
BayesianGaussianMixture(weight_concentration_prior_type='dirichlet_distribution') on the
identical data from the identical initial responsibilities (so both run the same EM
iterations), and prints the ratios against criterion's median estimates (scikit-learn: median wall time,
BLAS threads limited to $BLAS_THREADS, default 1).

Usage (repo root):  .venv/bin/python bench/bgmm_vs_sklearn.py [--no-cargo]
"""
import json
import os
import subprocess
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "python"))
from bgmm_sklearn import fit_case  # noqa: E402
from sklearn.mixture import BayesianGaussianMixture  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
TARGET = os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target"))
DATA = os.environ.get("BGMM_BENCH_DIR", os.path.join(TARGET, "bgmm_bench"))
REPEATS = {500: 15, 5000: 7}


def best_time(f, repeats):
    """Median wall time; BLAS limited to BLAS_THREADS (default 1: on a shared machine extra
    BLAS threads only oversubscribe the cores and inflate scikit-learn's time)."""
    times = []
    with threadpool_limits(limits=int(os.environ.get("BLAS_THREADS", "1"))):
        for _ in range(repeats):
            t = time.perf_counter()
            f()
            times.append(time.perf_counter() - t)
    return float(np.median(times))


def criterion_mean_s(name, n):
    path = os.path.join(TARGET, "criterion", "bgmm_fit", name, str(n), "new", "estimates.json")
    with open(path) as f:
        return json.load(f)["median"]["point_estimate"] * 1e-9


def main():
    if "--no-cargo" not in sys.argv:
        env = dict(os.environ, BGMM_BENCH_DIR=DATA)
        subprocess.run(["cargo", "bench", "--bench", "bgmm"], cwd=REPO, env=env, check=True)
    rows = []
    for n in (500, 5000):
        x = np.loadtxt(os.path.join(DATA, f"n{n}_X.csv"), delimiter=",")
        resp = np.loadtxt(os.path.join(DATA, f"n{n}_resp.csv"), delimiter=",")
        with open(os.path.join(DATA, f"n{n}_rust.json")) as f:
            info = json.load(f)
        k = info["k"]
        args = (x, resp, k, info["tol"], info["max_iter"], info["reg_covar"])
        g = fit_case(*args)
        t_given = best_time(lambda: fit_case(*args), REPEATS[n])

        def own_kmeans():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return BayesianGaussianMixture(
                    n_components=k, weight_concentration_prior_type="dirichlet_distribution",
                    random_state=0).fit(x)
        g_own = own_kmeans()
        t_own = best_time(own_kmeans, REPEATS[n])
        r_given = criterion_mean_s("given_init", n)
        r_kmeans = criterion_mean_s("kmeans_init", n)
        rows.append((n, info["n_iter"], int(g.n_iter_), int(g_own.n_iter_), t_given, t_own,
                     r_given, r_kmeans, info["lower_bound"], float(g.lower_bound_)))
    print()
    print("| N | iters glint | iters sklearn (same init) | iters sklearn (own k-means) "
          "| sklearn same init | sklearn own k-means | glint EM (given init) "
          "| glint fit (k-means incl.) | ratio same-init EM | ratio full fit (k-means incl.) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (n, it_r, it_s, it_o, t_given, t_own, r_given, r_kmeans, lb_r, lb_s) in rows:
        print(f"| {n} | {it_r} | {it_s} | {it_o} | {t_given*1e3:.2f} ms | {t_own*1e3:.2f} ms "
              f"| {r_given*1e3:.3f} ms | {r_kmeans*1e3:.3f} ms | {t_given/r_given:.1f}x "
              f"| {t_given/r_kmeans:.1f}x (vs sklearn own k-means: {t_own/r_kmeans:.1f}x) |")
        print(f"  lower bound glint {lb_r:.8f} sklearn {lb_s:.8f}")


if __name__ == "__main__":
    main()
