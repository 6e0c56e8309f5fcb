"""Mask quality of the segmenter on a BOP dataset, in Python (training's validation and a quick
check; the official figures come from ``glint segment-eval``, whose definitions these follow,
``src/eval/mask_ap.rs``): COCO-style class-agnostic mask AP at IoU 0.5 / 0.75 (predictions
ranked by score over all images, matched per image to the unmatched non-ignored GT of highest
IoU >= t, else to an ignored GT (then neither TP nor FP), else FP; monotone precision sampled
at COCO's 101 recall points) and the mean IoU of each non-ignored GT instance with its best
prediction. GT instances with ``visib_fract`` < 0.1 are ignored. Also the foreground IoU at
output resolution.

    python -m glint_segment.evaluate --model segment_fp32.onnx --data /tmp/segtest_cad [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from .io import IO, NO_INSTANCE, decode

#: IoU thresholds of the AP figures.
IOU_THRESHOLDS = (0.5, 0.75)
#: COCO's recall sampling points.
RECALL_POINTS = np.linspace(0.0, 1.0, 101)


def pair_iou(gt: np.ndarray, pred: np.ndarray):
    """(IoU [n_gt, n_pred], GT ids, pred ids) of two instance maps (gt: int, -1 = none;
    pred: uint32, NO_INSTANCE = none)."""
    g = gt.astype(np.int64).ravel()
    p = np.where(pred.ravel() == NO_INSTANCE, -1, pred.ravel().astype(np.int64))
    ng, npred = int(g.max()) + 1, int(p.max()) + 1
    gi, pi = np.arange(max(ng, 0)), np.arange(max(npred, 0))
    if ng <= 0 or npred <= 0:
        return np.zeros((max(ng, 0), max(npred, 0))), gi, pi
    both = (g >= 0) & (p >= 0)
    inter = np.bincount(g[both] * npred + p[both], minlength=ng * npred).reshape(ng, npred)
    ga = np.bincount(g[g >= 0], minlength=ng)
    pa = np.bincount(p[p >= 0], minlength=npred)
    union = ga[:, None] + pa[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1), 0.0), gi, pi


class MaskAp:
    """Accumulates images; ``report()`` gives AP50 / AP75 / mean best IoU."""

    def __init__(self, thresholds=IOU_THRESHOLDS):
        self.thresholds = tuple(thresholds)
        self.ranked = {t: [] for t in self.thresholds}  # (score, image, id, tp)
        self.n_gt = 0
        self.best = []
        self.images = 0

    def add(self, gt: np.ndarray, ignored, pred: np.ndarray, scores: np.ndarray) -> dict:
        iou, gi, pi = pair_iou(gt, pred)
        present = np.unique(gt[gt >= 0])
        ign = set(int(i) for i in ignored)
        counted = [int(g) for g in present if int(g) not in ign]
        self.n_gt += len(counted)
        best = [float(iou[g].max()) if iou.shape[1] else 0.0 for g in counted]
        self.best += best
        order = sorted(range(len(pi)), key=lambda j: (-float(scores[j]), j))
        for t in self.thresholds:
            matched = set()
            for j in order:
                cands = [(g not in ign, iou[g, j], g) for g in present if iou[g, j] >= t and g not in matched]
                cands = [c for c in cands if c[0]] or cands
                if not cands:
                    self.ranked[t].append((-float(scores[j]), self.images, j, True, False))
                    continue
                take = max(cands)
                if take[0]:
                    matched.add(take[2])
                    self.ranked[t].append((-float(scores[j]), self.images, j, False, True))
                # matched to an ignored GT: neither TP nor FP
        self.images += 1
        return {"gt": len(counted), "pred": len(pi), "mean_best_iou": float(np.mean(best)) if best else 0.0}

    def ap(self, t: float) -> float:
        rows = sorted(self.ranked[t])
        if not self.n_gt:
            return 0.0
        tp = np.array([r[4] for r in rows], dtype=np.float64)
        if not tp.size:
            return 0.0
        ctp, cfp = np.cumsum(tp), np.cumsum(1 - tp)
        recall, precision = ctp / self.n_gt, ctp / (ctp + cfp)
        precision = np.maximum.accumulate(precision[::-1])[::-1]
        at = np.searchsorted(recall, RECALL_POINTS, side="left")
        return float(np.mean([precision[i] if i < precision.size else 0.0 for i in at]))

    def report(self) -> dict:
        out = {f"ap{int(round(t * 100))}": self.ap(t) for t in self.thresholds}
        out["mean_best_iou"] = float(np.mean(self.best)) if self.best else 0.0
        out["gt_instances"] = self.n_gt
        out["images"] = self.images
        return out


def foreground_iou(fg_logit: np.ndarray, inst: np.ndarray) -> tuple[int, int]:
    """(intersection, union) of predicted and GT foreground at output resolution."""
    p = fg_logit.reshape(inst.shape) > IO.foreground_logit_threshold
    g = inst >= 0
    return int((p & g).sum()), int((p | g).sum())


def evaluate_frames(run, frames, width: int, height: int) -> dict:
    """``run(x f32 [1, 5, 360, 640]) -> (foreground, center, offset)`` over prepared frames
    (``data.Frame`` with ``gt_full``)."""
    acc, inter, union, seconds = MaskAp(), 0, 0, 0.0
    for f in frames:
        x = f.x.astype(np.float32)[None]
        t0 = time.time()
        fg, ce, of = run(x)
        mask, scores = decode(fg, ce, of, width, height)
        seconds += time.time() - t0
        acc.add(f.gt_full, f.ignored, mask, scores)
        i, u = foreground_iou(fg, f.inst)
        inter, union = inter + i, union + u
    rep = acc.report()
    rep["foreground_iou"] = inter / union if union else 0.0
    rep["seconds_per_frame"] = seconds / max(1, len(frames))
    return rep


def main(argv=None) -> None:
    from . import data
    from .export import session

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, help="ONNX model (the contract's names and shapes)")
    p.add_argument("--data", required=True, help="BOP dataset root(s), comma-separated")
    p.add_argument("--threads", type=int, default=1, help="ONNX Runtime intra-op threads")
    p.add_argument("--out", help="write the report as JSON here too")
    args = p.parse_args(argv)
    sess = session(args.model, args.threads)
    names = list(IO.output_names)
    report = {}
    for root in args.data.split(","):
        frames = data.load_dataset(root, with_gt=True)
        h, w = frames[0].gt_full.shape
        report[root] = evaluate_frames(lambda x: sess.run(names, {IO.input_name: x}), frames, w, h)
    text = json.dumps(report, indent=1)
    print(text)
    if args.out:
        open(args.out, "w").write(text + "\n")


if __name__ == "__main__":
    main()
