"""Ranking quality of a metric on a data file (``train.evaluate``'s numbers).

    python -m glint_metric.evaluate --checkpoint runs/wr/model.pt --data val.glmd
    python -m glint_metric.evaluate --gpm --data val.glmd
    python -m glint_metric.evaluate --untrained --data val.glmd    # a fresh network, seed 0
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from .data import MetricData
from .model import GeneralPerceptualMetric, SiameseMetric
from .train import DEFAULT_WIDTH, evaluate, load_checkpoint, score_file


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--checkpoint")
    which.add_argument("--gpm", action="store_true", help="general perceptual metric (random AlexNet, seed 0)")
    which.add_argument("--untrained", action="store_true", help="SiameseMetric at its seed-0 initialization")
    p.add_argument("--data", required=True)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.checkpoint:
        model = load_checkpoint(args.checkpoint)[0]
    elif args.gpm:
        model = GeneralPerceptualMetric(seed=0)
    else:
        model = SiameseMetric(width=DEFAULT_WIDTH)
    data = MetricData(args.data)
    idx = np.arange(len(data))
    print(json.dumps(evaluate(score_file(model, data, idx), data, idx)))


if __name__ == "__main__":
    main()
