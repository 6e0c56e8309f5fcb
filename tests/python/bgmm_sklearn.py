"""Parity reference for glint's BGMM (tests/bgmm.rs, bench/bgmm_vs_sklearn.py).

Usage: bgmm_sklearn.py <dir>
Reads <dir>/manifest.json: {"cases": [{"name", "k", "tol", "max_iter", "reg_covar"}]} and for
each case <name>_X.csv (N×D) and <name>_resp.csv (N×K, the initial responsibilities glint
computed). Fits scikit-learn's BayesianGaussianMixture(weight_concentration_prior_type=
'dirichlet_distribution') starting from exactly those responsibilities (the instance's
_initialize_parameters is replaced by _initialize(X, resp0); everything else — priors, update
order, convergence test — is scikit-learn's own) and writes <name>_sk.json.
"""
import json
import sys
import warnings

import numpy as np
from sklearn.mixture import BayesianGaussianMixture


def fit_case(x, resp0, k, tol, max_iter, reg_covar):
    g = BayesianGaussianMixture(
        n_components=k,
        weight_concentration_prior_type="dirichlet_distribution",
        covariance_type="full",
        tol=tol,
        max_iter=max_iter,
        reg_covar=reg_covar,
        random_state=0,
    )

    def injected(X, random_state, xp=None):
        g._initialize(X, resp0)

    g._initialize_parameters = injected
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g.fit(x)
    return g


def main():
    out_dir = sys.argv[1]
    with open(f"{out_dir}/manifest.json") as f:
        manifest = json.load(f)
    for case in manifest["cases"]:
        name = case["name"]
        x = np.loadtxt(f"{out_dir}/{name}_X.csv", delimiter=",", ndmin=2)
        resp0 = np.loadtxt(f"{out_dir}/{name}_resp.csv", delimiter=",", ndmin=2)
        g = fit_case(x, resp0, case["k"], case["tol"], case["max_iter"], case["reg_covar"])
        res = {
            "weights": g.weights_.tolist(),
            "means": g.means_.tolist(),
            "covariances": g.covariances_.tolist(),
            "lower_bound": float(g.lower_bound_),
            "n_iter": int(g.n_iter_),
            "converged": bool(g.converged_),
            "score_samples": g.score_samples(x).tolist(),
            "predict": g.predict(x).tolist(),
        }
        with open(f"{out_dir}/{name}_sk.json", "w") as f:
            json.dump(res, f)


if __name__ == "__main__":
    main()
