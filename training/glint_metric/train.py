"""Trains the perceptual metric on ``glint metric-data`` files.

    python -m glint_metric.train --data train.glmd --val val.glmd --loss wr --out runs/wr

Seeded (torch, numpy), tqdm progress bar, loss curve saved as ``loss.png`` (matplotlib, Agg),
checkpoint ``model.pt`` (state dict + model config + data header) and ``history.json``; runs
on CUDA when available, else on the CPU. Validation metrics per epoch (``evaluate``): mean
per-window Spearman correlation of s with -e, pairwise ranking accuracy on clearly ordered
pairs (n(e) apart by more than x_limit), how often the best-scored sample is correct (ADD-S to
T0 < 0.1 d) and is T0 itself, and the mean e of the best-scored sample against the mean e of
all samples (what picking at random gives).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from . import losses
from .crop import prepare_image, prepare_render
from .data import MetricData
from .model import SiameseMetric, build

#: Adam learning rate: the paper's 1e-4 is for 200 GPU epochs; a few CPU epochs need more.
DEFAULT_LR = 1e-3
#: Windows per optimizer step (the paper's batch is 16 on a V100).
DEFAULT_BATCH_WINDOWS = 4
#: Default encoder width (1.0 = Zhao et al.'s channels).
DEFAULT_WIDTH = 0.25


def device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def window_tensors(data: MetricData, i: int, samples: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Prepared inputs of record ``i``: render [K', 2, 128, 128], image [2, 128, 128]."""
    w = data.window(i)
    depth, shade = (w.depth, w.shade) if samples is None else (w.depth[samples], w.shade[samples])
    return prepare_render(depth, shade, data.diameter_m), prepare_image(w.gray)


def batch(data: MetricData, idx, samples: np.ndarray | None = None):
    """Tensors of several windows: render [B, K', 2, H, W], image [B, 2, H, W]."""
    rs, gs = zip(*(window_tensors(data, int(i), samples) for i in idx))
    return torch.from_numpy(np.stack(rs)), torch.from_numpy(np.stack(gs))


def window_loss(kind: str, scores: torch.Tensor, e_m: torch.Tensor, adds_m: torch.Tensor, data: MetricData) -> torch.Tensor:
    if kind == "triplet":
        return losses.triplet(scores, adds_m, data.diameter_m)
    n = losses.normalized_error(e_m, data.window_px)
    if kind == "wr":
        return losses.wr_infonce(scores, n)
    if kind == "rince":
        return losses.ranking_infonce(scores, n)
    raise ValueError(f"unknown loss {kind!r} (choose from {losses.LOSSES})")


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    ra, rb = ra - ra.mean(), rb - rb.mean()
    den = np.sqrt((ra * ra).sum() * (rb * rb).sum())
    return float((ra * rb).sum() / den) if den > 0 else 0.0


@torch.no_grad()
def score_file(model: torch.nn.Module, data: MetricData, indices, batch_windows: int = DEFAULT_BATCH_WINDOWS) -> np.ndarray:
    """Scores [len(indices), K] of every sample of the given records."""
    model.eval()
    dev = next(iter(model.parameters())).device
    out = []
    for start in range(0, len(indices), batch_windows):
        r, g = batch(data, indices[start : start + batch_windows])
        out.append(model.score_windows(r.to(dev), g.to(dev)).cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, data.samples))


def evaluate(scores: np.ndarray, data: MetricData, indices) -> dict:
    """Ranking quality of ``scores`` [N, K] on records ``indices``."""
    e = data.e_m[indices]
    adds = data.adds_m[indices]
    n = e / losses.E_UNIT_M * (losses.NETWORK_PX / data.window_px)
    rho = [spearman(s, -ee) for s, ee in zip(scores, e)]
    clear = n[:, None, :] - n[:, :, None] > losses.X_LIMIT  # j clearly worse than i
    right = scores[:, :, None] > scores[:, None, :]
    pairs = int(clear.sum())
    best = scores.argmax(axis=1)
    correct = adds[np.arange(len(best)), best] < losses.TRIPLET_POSITIVE_FRACTION * data.diameter_m
    rows = np.arange(len(best))
    return {
        "spearman": float(np.mean(rho)) if rho else 0.0,
        "pair_accuracy": float((clear & right).sum() / pairs) if pairs else 0.0,
        "top1_correct": float(correct.mean()) if len(best) else 0.0,
        "t0_top1": float((best == 0).mean()) if len(best) else 0.0,
        "top1_e_mm": float(e[rows, best].mean() * 1e3) if len(best) else 0.0,
        "mean_e_mm": float(e.mean() * 1e3) if len(best) else 0.0,
        "windows": int(len(indices)),
    }


def plot(history: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 3.8))
    steps = np.arange(1, len(history["train_loss"]) + 1)
    ax0.plot(steps, history["train_loss"], lw=0.8, alpha=0.5, label="train (per step)")
    if len(steps) >= 5:
        k = max(1, len(steps) // 20)
        smooth = np.convolve(history["train_loss"], np.ones(k) / k, mode="valid")
        ax0.plot(steps[k - 1 :], smooth, lw=1.8, label=f"train (mean of {k})")
    ax0.set_xlabel("step")
    ax0.set_ylabel("loss")
    ax0.legend()
    ax0.set_title(title)
    if history["val"]:
        ep = [v["epoch"] for v in history["val"]]
        for key in ("spearman", "pair_accuracy", "top1_correct", "t0_top1"):
            ax1.plot(ep, [v[key] for v in history["val"]], marker="o", label=key)
        ax1.set_xlabel("epoch")
        ax1.set_ylim(-0.05, 1.05)
        ax1.legend()
        ax1.set_title("validation")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train(args: argparse.Namespace) -> dict:
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    if args.threads:
        torch.set_num_threads(args.threads)
    dev = device()
    data = MetricData(args.data)
    val = MetricData(args.val) if args.val else None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = SiameseMetric(width=args.width).to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    history = {"train_loss": [], "val": [], "seconds": 0.0}
    train_idx = np.arange(len(data))
    steps_per_epoch = int(np.ceil(len(train_idx) / args.batch_windows))
    if args.max_steps:
        steps_per_epoch = min(steps_per_epoch, args.max_steps)
    k_all = np.arange(data.samples)
    start = time.time()
    for epoch in range(1, args.epochs + 1):
        model.train()
        order = rng.permutation(train_idx)
        bar = tqdm(range(steps_per_epoch), desc=f"{args.loss} epoch {epoch}/{args.epochs}", unit="step")
        for step in bar:
            idx = order[step * args.batch_windows : (step + 1) * args.batch_windows]
            # Sample 0 (T0) always, plus a random subset of the perturbations.
            if args.samples and args.samples < data.samples:
                ks = np.concatenate([[0], 1 + rng.choice(data.samples - 1, args.samples - 1, replace=False)])
            else:
                ks = k_all
            r, g = batch(data, idx, ks)
            e = torch.from_numpy(data.e_m[idx][:, ks]).to(dev)
            adds = torch.from_numpy(data.adds_m[idx][:, ks]).to(dev)
            scores = model.score_windows(r.to(dev), g.to(dev))
            loss = window_loss(args.loss, scores, e, adds, data)
            opt.zero_grad()
            loss.backward()
            opt.step()
            history["train_loss"].append(float(loss.detach()))
            bar.set_postfix(loss=f"{history['train_loss'][-1]:.3f}")
        if val is not None:
            vi = np.arange(len(val))
            metrics = evaluate(score_file(model, val, vi), val, vi)
            metrics["epoch"] = epoch
            history["val"].append(metrics)
            tqdm.write(f"epoch {epoch}: {json.dumps(metrics)}")
    history["seconds"] = time.time() - start
    config = dict(model.config)
    torch.save(
        {"config": config, "state_dict": model.state_dict(), "loss": args.loss, "data_header": data.header},
        out / "model.pt",
    )
    history["args"] = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    history["device"] = str(dev)
    history["torch"] = torch.__version__
    (out / "history.json").write_text(json.dumps(history, indent=1))
    plot(history, out / "loss.png", f"{args.loss} ({Path(args.data).name})")
    return history


def load_checkpoint(path: str | Path) -> tuple[torch.nn.Module, dict]:
    ck = torch.load(path, map_location="cpu", weights_only=False)
    model = build(ck["config"])
    model.load_state_dict(ck["state_dict"])
    model.eval()
    return model, ck


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="training .glmd file")
    p.add_argument("--val", help="validation .glmd file (scenes not used for training)")
    p.add_argument("--loss", choices=losses.LOSSES, default="wr")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--batch-windows", type=int, default=DEFAULT_BATCH_WINDOWS)
    p.add_argument("--samples", type=int, default=0, help="samples per window per step (T0 + random perturbations; 0 = all)")
    p.add_argument("--max-steps", type=int, default=0, help="cap steps per epoch (0 = whole file)")
    p.add_argument("--width", type=float, default=DEFAULT_WIDTH)
    p.add_argument("--lr", type=float, default=DEFAULT_LR)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)")
    train(p.parse_args(argv))


if __name__ == "__main__":
    main()
