"""Trains the segmenter on ``glint synth`` BOP datasets (issue #17 deliverable 2).

    python -m glint_segment.train --data /work/segdata/sparse_real,/work/segdata/dense_real \
        --val /work/segdata/val --epochs 6 --batch 8 --crop 192x320 --out runs/seg

Seeded (torch, numpy), tqdm progress bar, checkpoint ``model.pt`` (state dict + config),
``history.json`` and ``loss.png`` (matplotlib, Agg: train loss per step and its parts,
validation per epoch); CUDA when available, else the CPU. Frames are prepared once
(``data.load_dataset``, cached next to the data) and randomized per step (``data.Augment``);
training uses random crops (the net is fully convolutional; the export is at the contract's
full 640 x 360).

Loss = BCE(foreground) + focal(centre) + ``OFFSET_LOSS_WEIGHT`` * L1(offset):
* foreground: binary cross-entropy of the logit on every output pixel;
* centre: CenterNet's penalty-reduced focal loss (Zhou et al. 2019; alpha 2, beta 4) on the
  centre logit against the Gaussian heatmap, normalized by the number of centres;
* offset: mean L1 (output px) over the pixels of instances with a centre (Panoptic-DeepLab).

Validation per epoch on whole frames (``evaluate``): the contract's decode at full frame
resolution, mask AP50 / AP75, mean best IoU of the GT instances, foreground IoU, losses.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F
from tqdm import tqdm

from . import data as segdata
from .evaluate import evaluate_frames
from .model import CenterOffsetNet, build, count_macs
from .io import IO

#: AdamW learning rate (cosine decay to zero over the run, after a short linear warm-up).
DEFAULT_LR = 3e-3
#: Warm-up steps of the learning rate.
WARMUP_STEPS = 50
#: AdamW weight decay.
WEIGHT_DECAY = 1e-4
#: Samples per optimizer step.
DEFAULT_BATCH = 8
#: Training crop of the prepared input, HxW (multiples of 8).
DEFAULT_CROP = "192x320"
#: Weight of the offset L1 (output px) in the loss.
OFFSET_LOSS_WEIGHT = 0.1
#: CenterNet focal loss exponents.
FOCAL_ALPHA, FOCAL_BETA = 2.0, 4.0
#: Heatmap values at or above this are the focal loss's positives (exactly 1 at each centre).
POSITIVE_HEAT = 0.999


def device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def focal_loss(logit: torch.Tensor, heat: torch.Tensor) -> torch.Tensor:
    pos = heat >= POSITIVE_HEAT
    p = torch.sigmoid(logit)
    logp, log1mp = F.logsigmoid(logit), F.logsigmoid(-logit)
    pos_l = -((1 - p) ** FOCAL_ALPHA) * logp * pos
    neg_l = -((1 - heat) ** FOCAL_BETA) * (p**FOCAL_ALPHA) * log1mp * (~pos)
    return (pos_l.sum() + neg_l.sum()) / pos.sum().clamp(min=1)


def losses(model: CenterOffsetNet, x, fg, heat, off, w) -> dict:
    r = model.raw(x)
    from .model import OFFSET_SCALE

    l_fg = F.binary_cross_entropy_with_logits(r[:, 0], fg)
    l_c = focal_loss(r[:, 1], heat)
    l_o = ((r[:, 2:4] * OFFSET_SCALE - off).abs().sum(1) * w).sum() / w.sum().clamp(min=1)
    total = l_fg + l_c + OFFSET_LOSS_WEIGHT * l_o
    return {"loss": total, "foreground": l_fg, "center": l_c, "offset_px": l_o}


def batch(frames, idx, aug: segdata.Augment, crop, dev):
    parts = [aug(frames[int(i)], crop) for i in idx]
    return [torch.from_numpy(np.stack(p)).to(dev) for p in zip(*parts)]


def parse_crop(text: str | None):
    if not text or text == "full":
        return None
    h, w = (int(v) for v in text.lower().split("x"))
    if h % 8 or w % 8 or h > IO.height or w > IO.width:
        raise ValueError(f"crop {text}: multiples of 8 up to {IO.height}x{IO.width}")
    return h, w


@torch.no_grad()
def validate(model, frames) -> dict:
    model.eval()
    dev = next(iter(model.parameters())).device
    h, w = frames[0].gt_full.shape

    def run(x):
        fg, ce, of = model(torch.from_numpy(x).to(dev))
        return fg.cpu().numpy(), ce.cpu().numpy(), of.cpu().numpy()

    rep = evaluate_frames(run, frames, w, h)
    aug = segdata.Augment(0, enabled=False)
    parts = [losses(model, *batch(frames, [i], aug, None, dev)) for i in range(len(frames))]
    for k in parts[0] if parts else ():
        rep[f"loss_{k}"] = float(np.mean([float(p[k]) for p in parts]))
    model.train()
    return rep


def plot(history: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4))
    tr = history["train"]
    steps = np.arange(1, len(tr["loss"]) + 1)
    k = max(1, len(steps) // 25)
    for key in ("loss", "foreground", "center"):
        y = np.asarray(tr[key])
        if len(y) >= k:
            ax0.plot(steps[k - 1 :], np.convolve(y, np.ones(k) / k, mode="valid"), label=f"train {key} (mean of {k})")
    if history["val"]:
        ep_steps = [v["step"] for v in history["val"]]
        ax0.plot(ep_steps, [v["loss_loss"] for v in history["val"]], "o-", label="val loss")
    ax0.set_yscale("log")
    ax0.set_xlabel("step")
    ax0.legend(fontsize=8)
    ax0.set_title(title)
    if history["val"]:
        ep = [v["epoch"] for v in history["val"]]
        for key in ("ap50", "ap75", "mean_best_iou", "foreground_iou"):
            ax1.plot(ep, [v[key] for v in history["val"]], marker="o", label=key)
        ax1.set_xlabel("epoch")
        ax1.set_ylim(-0.05, 1.05)
        ax1.legend(fontsize=8)
        ax1.set_title("validation (whole frames, contract decode)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train(args: argparse.Namespace) -> dict:
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    if args.threads:
        torch.set_num_threads(args.threads)
    dev = device()
    crop = parse_crop(args.crop)
    frames = [f for root in args.data.split(",") for f in segdata.load_dataset(root)]
    val = segdata.load_dataset(args.val, with_gt=True) if args.val else []
    if args.val_images:
        val = val[: args.val_images]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = CenterOffsetNet(width=args.width).to(dev)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=WEIGHT_DECAY)
    steps_per_epoch = args.steps_per_epoch or int(np.ceil(len(frames) / args.batch))
    total = steps_per_epoch * args.epochs

    def lr_at(step: int) -> float:
        if step < WARMUP_STEPS:
            return args.lr * (step + 1) / WARMUP_STEPS
        return 0.5 * args.lr * (1 + np.cos(np.pi * (step - WARMUP_STEPS) / max(1, total - WARMUP_STEPS)))

    aug = segdata.Augment(args.seed + 1)
    history = {"train": {k: [] for k in ("loss", "foreground", "center", "offset_px")}, "val": [], "seconds": 0.0}
    start, step = time.time(), 0
    for epoch in range(1, args.epochs + 1):
        model.train()
        order = np.concatenate([rng.permutation(len(frames)) for _ in range(int(np.ceil(steps_per_epoch * args.batch / len(frames))))])
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch}/{args.epochs}", unit="step")
        for s in bar:
            for g in opt.param_groups:
                g["lr"] = lr_at(step)
            idx = order[s * args.batch : (s + 1) * args.batch]
            parts = losses(model, *batch(frames, idx, aug, crop, dev))
            opt.zero_grad()
            parts["loss"].backward()
            opt.step()
            step += 1
            for k, v in parts.items():
                history["train"][k].append(float(v.detach()))
            bar.set_postfix(loss=f"{history['train']['loss'][-1]:.3f}", off=f"{history['train']['offset_px'][-1]:.2f}")
        if val:
            metrics = validate(model, val)
            metrics.update(epoch=epoch, step=step, seconds=time.time() - start)
            history["val"].append(metrics)
            tqdm.write(f"epoch {epoch}: " + json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in metrics.items()}))
        history["seconds"] = time.time() - start
        save(model, out, history, args)
    return history


def save(model, out: Path, history: dict, args) -> None:
    torch.save({"config": dict(model.config), "state_dict": model.state_dict()}, out / "model.pt")
    history["args"] = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    history["device"] = str(next(iter(model.parameters())).device)
    history["torch"] = torch.__version__
    history["parameters"] = int(sum(p.numel() for p in model.parameters()))
    history["macs_full_input"] = int(count_macs(build(model.config), IO.height, IO.width))
    (out / "history.json").write_text(json.dumps(history, indent=1))
    plot(history, out / "loss.png", f"segmenter ({len(history['train']['loss'])} steps)")


def load_checkpoint(path: str | Path) -> tuple[CenterOffsetNet, dict]:
    ck = torch.load(path, map_location="cpu", weights_only=False)
    model = build(ck["config"])
    model.load_state_dict(ck["state_dict"])
    model.eval()
    return model, ck


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="training BOP dataset root(s), comma-separated")
    p.add_argument("--val", help="validation BOP dataset root (scenes not used for training)")
    p.add_argument("--val-images", type=int, default=0, help="validate on the first N images only (0 = all)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--steps-per-epoch", type=int, default=0, help="0 = one pass over the frames")
    p.add_argument("--batch", type=int, default=DEFAULT_BATCH)
    p.add_argument("--crop", default=DEFAULT_CROP, help="HxW crop of the prepared input, or 'full'")
    p.add_argument("--width", type=float, default=1.0, help="channel width multiplier")
    p.add_argument("--lr", type=float, default=DEFAULT_LR)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)")
    train(p.parse_args(argv))


if __name__ == "__main__":
    main()
