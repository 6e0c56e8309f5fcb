"""How the contract's decoding bounds the segmenter and reacts to its parameters (issue #17;
the figures of ``models/segment/PROVENANCE.md`` and the README's "Instance segmentation"):

- ``targets``: decode the training targets themselves (foreground = the GT instances, centre =
  the Gaussian target, offset = the offset target), i.e. what a perfect network would give at
  the contract's output resolution; the mask AP this reaches is the ceiling of any model.
- ``sweep``: decode one model's outputs with other ``nms_radius`` / ``center_threshold``
  values (chosen on validation frames only, never on the unseen test parts).

    python -m glint_segment.decode_study targets --data DIR[,DIR]
    python -m glint_segment.decode_study sweep --model M.onnx --data DIR --radii 3,5,7 --thresholds 0.1,0.2,0.3
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

from .evaluate import MaskAp
from .io import IO, decode

#: Foreground logit given to GT part pixels (and its negative to the rest) as perfect outputs.
PERFECT_LOGIT = 1.0


def perfect_outputs(frame):
    """(foreground, center, offset) a perfect network would output for ``frame``."""
    fg = np.where(frame.inst >= 0, PERFECT_LOGIT, -PERFECT_LOGIT).astype(np.float32)
    return fg, frame.heat.astype(np.float32), frame.offset.astype(np.float32)


def ap_of(frames, outputs, io=IO) -> dict:
    """Mask AP of decoding ``outputs`` (one triple per frame) with contract ``io``."""
    acc = MaskAp()
    for f, (fg, ce, of) in zip(frames, outputs):
        h, w = f.gt_full.shape
        mask, scores = decode(fg, ce, of, w, h, io=io)
        acc.add(f.gt_full, f.ignored, mask, scores)
    return acc.report()


def main(argv=None) -> None:
    from . import data
    from .export import session

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("targets", help="decode the training targets (the resolution's ceiling)")
    t.add_argument("--data", required=True, help="BOP dataset root(s), comma-separated")
    s = sub.add_parser("sweep", help="decode a model's outputs with other peak parameters")
    s.add_argument("--model", required=True)
    s.add_argument("--data", required=True, help="BOP dataset root(s), comma-separated")
    s.add_argument("--radii", default="3,5,7", help="nms_radius values")
    s.add_argument("--thresholds", default="0.1,0.2,0.3", help="center_threshold values")
    s.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    report = {}
    for root in args.data.split(","):
        frames = data.load_dataset(root, with_gt=True)
        if args.cmd == "targets":
            report[root] = ap_of(frames, [perfect_outputs(f) for f in frames])
            continue
        sess = session(args.model, args.threads)
        names = list(IO.output_names)
        outs = [sess.run(names, {IO.input_name: f.x.astype(np.float32)[None]}) for f in frames]
        rows = []
        for r in (int(v) for v in args.radii.split(",")):
            for c in (float(v) for v in args.thresholds.split(",")):
                io = dataclasses.replace(IO, nms_radius=r, center_threshold=np.float32(c))
                rows.append({"nms_radius": r, "center_threshold": c, **ap_of(frames, outs, io)})
        report[root] = rows
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
