"""How the WR-InfoNCE weight curve meets a data file's errors, per unit of e in n(e).

    python -m glint_metric.stats --data train.glmd

For each candidate unit (m, cm, mm) prints the quantiles of n(e) = e * 128 / S and, over all
ordered pairs (i, j) of a window with n_j > n_i, the fraction whose weight is ~0 (w < 0.01),
on the ramp (0.01 <= w <= 1, x <= x_limit) and 1 (x > x_limit). The unit used by
``losses.normalized_error`` is the one whose pairs are neither all ~0 nor all 1.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from . import losses
from .data import MetricData

UNITS_M = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
#: Below this weight a pair barely counts.
NEGLIGIBLE_W = 0.01


def unit_table(data: MetricData) -> dict:
    out = {}
    for name, unit in UNITS_M.items():
        n = data.e_m / unit * (losses.NETWORK_PX / data.window_px)
        x = n[:, None, :] - n[:, :, None]
        x = x[x > 0]
        w = losses.weight(torch.from_numpy(x)).numpy()
        out[name] = {
            "n_quantiles": {f"p{q}": float(np.percentile(n[:, 1:], q)) for q in (10, 50, 90, 100)},
            "pairs": int(x.size),
            "w_negligible": float((w < NEGLIGIBLE_W).mean()),
            "w_ramp": float(((w >= NEGLIGIBLE_W) & (x <= losses.X_LIMIT)).mean()),
            "w_one": float((x > losses.X_LIMIT).mean()),
        }
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    args = p.parse_args(argv)
    data = MetricData(args.data)
    pos = data.adds_m[:, 1:] < losses.TRIPLET_POSITIVE_FRACTION * data.diameter_m
    report = {
        "windows": len(data),
        "window_px": data.window_px,
        "e_mm_quantiles": {f"p{q}": float(np.percentile(data.e_m[:, 1:] * 1e3, q)) for q in (10, 50, 90)},
        "perturbations_adds_below_0.1d": float(pos.mean()),
        "units": unit_table(data),
    }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
