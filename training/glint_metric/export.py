"""ONNX export, static int8 quantization and the fp32/int8 parity report.

    python -m glint_metric.export onnx --checkpoint runs/wr/model.pt --out metric_fp32.onnx
    python -m glint_metric.export onnx --gpm --out gpm_fp32.onnx
    python -m glint_metric.export int8 --fp32 metric_fp32.onnx --calib calib.glmd --out metric_int8.onnx
    python -m glint_metric.export parity --fp32 metric_fp32.onnx --int8 metric_int8.onnx --data test.glmd --out parity.json
    python -m glint_metric.export reference --model metric_fp32.onnx --data test.glmd --window 0 --out DIR
    python -m glint_metric.export ops --model metric_int8.onnx      # operators before/after ORT's optimizer

The ONNX graph has the contract's names and shapes (``training/metric_io.json``): inputs
``render`` and ``image`` float32 [batch, 2, 128, 128] (batch symbolic), output ``score``
float32 [batch]. int8: ``quant_pre_process`` first, then ``quantize_static`` in QDQ format
with per-channel s8 weights and u8 activations (reference/onnxruntime.md: with s8 activations
ORT leaves convs in fp32 on x86), calibrated (MinMax) on prepared crops of windows that were
not used for training.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch

from .data import MetricData
from .io import IO
from .model import GeneralPerceptualMetric
from .train import load_checkpoint, window_tensors

#: Windows of the calibration file used by default (each gives K pairs).
DEFAULT_CALIB_WINDOWS = 16
#: Operators quantized to int8 (None = every operator ORT can quantize).
DEFAULT_QUANTIZED_OPS: tuple[str, ...] | None = ("Conv",)


def export_onnx(model: torch.nn.Module, out: Path) -> Path:
    """Exports ``model(render, image) -> score`` with the contract's names and shapes."""
    model = model.eval().cpu()
    size = IO.size_px
    example = (torch.zeros(2, 2, size, size), torch.zeros(2, 2, size, size))
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(
        model,
        example,
        str(out),
        input_names=[IO.render_input, IO.image_input],
        output_names=[IO.score_output],
        dynamic_axes={IO.render_input: {0: "batch"}, IO.image_input: {0: "batch"}, IO.score_output: {0: "batch"}},
        opset_version=IO.opset,
        dynamo=False,
    )
    m = onnx.load(str(out))
    onnx.checker.check_model(m)
    return out


def session(path: Path, threads: int = 1) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def window_pairs(data: MetricData, i: int) -> dict[str, np.ndarray]:
    """The K (render, image) pairs of record ``i`` as model feeds."""
    r, g = window_tensors(data, i)
    return {IO.render_input: r, IO.image_input: np.repeat(g[None], r.shape[0], axis=0)}


class CalibrationReader:
    """``onnxruntime.quantization.CalibrationDataReader`` over windows of a data file."""

    def __init__(self, data: MetricData, indices):
        self.data, self.indices, self.at = data, list(indices), 0

    def get_next(self):
        if self.at >= len(self.indices):
            return None
        self.at += 1
        return window_pairs(self.data, self.indices[self.at - 1])

    def rewind(self):
        self.at = 0


def scene_range(text: str | None, data: MetricData) -> np.ndarray:
    """Record indices of scenes FIRST-LAST (all records without a range)."""
    if not text:
        return np.arange(len(data))
    first, _, last = text.partition("-")
    return data.indices_of_scenes(range(int(first), int(last or first) + 1))


def quantize_int8(
    fp32: Path,
    calib: MetricData,
    out: Path,
    windows: int = DEFAULT_CALIB_WINDOWS,
    seed: int = 0,
    pool=None,
    op_types: tuple[str, ...] | None = DEFAULT_QUANTIZED_OPS,
) -> Path:
    """Static int8 (see the module docs), calibrated on ``windows`` records drawn (seeded) from
    ``pool`` (record indices; default all)."""
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    pool = np.arange(len(calib)) if pool is None else np.asarray(pool)
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(pool, size=min(windows, len(pool)), replace=False))
    with tempfile.TemporaryDirectory() as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(fp32), str(pre))
        quantize_static(
            str(pre),
            str(out),
            CalibrationReader(calib, idx),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
            op_types_to_quantize=list(op_types) if op_types else None,
        )
    return out


def scores(sess: ort.InferenceSession, data: MetricData, indices) -> np.ndarray:
    return np.stack([sess.run([IO.score_output], window_pairs(data, int(i)))[0] for i in indices])


def parity(fp32: Path, int8: Path, data: MetricData, windows: int = 0, pool=None) -> dict:
    """fp32 vs int8 on every sample of the first ``windows`` records of ``pool`` (record
    indices, default all; 0 = every one): score differences and how often the winner (the
    best-scored sample of a window) changes."""
    idx = np.arange(len(data)) if pool is None else np.asarray(pool)
    idx = idx[:windows] if windows else idx
    a, b = scores(session(fp32), data, idx), scores(session(int8), data, idx)
    d = np.abs(a - b)
    return {
        "windows": int(len(idx)),
        "samples": int(a.size),
        "fp32_score_range": [float(a.min()), float(a.max())],
        "max_abs_diff": float(d.max()),
        "mean_abs_diff": float(d.mean()),
        "winner_changed": int((a.argmax(1) != b.argmax(1)).sum()),
        "winner_changed_fraction": float((a.argmax(1) != b.argmax(1)).mean()),
        "pearson": float(np.corrcoef(a.ravel(), b.ravel())[0, 1]),
    }


def reference(model: Path, data: MetricData, window: int, out: Path, threads: int = 1) -> dict:
    """The Python side of the Rust parity test (``tests/metric.rs``): record ``window``'s
    prepared inputs and onnxruntime's scores, as raw little-endian float32 files
    ``render.f32`` [K, 2, 128, 128], ``image.f32`` [2, 128, 128] and ``scores.f32`` [K]."""
    feeds = window_pairs(data, window)
    scores_k = session(model, threads).run([IO.score_output], feeds)[0]
    out.mkdir(parents=True, exist_ok=True)
    feeds[IO.render_input].astype("<f4").tofile(out / "render.f32")
    feeds[IO.image_input][0].astype("<f4").tofile(out / "image.f32")
    np.asarray(scores_k, dtype="<f4").tofile(out / "scores.f32")
    return {"samples": int(scores_k.shape[0]), "window": window, "out": str(out)}


def op_counts(model: Path) -> dict:
    """Operator counts of ``model`` as exported and after ONNX Runtime's full graph
    optimization on this CPU (what the int8/fp32 speed difference comes from: fused or
    left-over QuantizeLinear/DequantizeLinear, Transpose, layout reorders)."""
    from collections import Counter

    with tempfile.TemporaryDirectory() as tmp:
        so = ort.SessionOptions()
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.optimized_model_filepath = str(Path(tmp) / "optimized.onnx")
        ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])
        optimized = onnx.load(so.optimized_model_filepath)
    exported = onnx.load(str(model))

    def count(m) -> dict:
        return dict(Counter(n.op_type for n in m.graph.node).most_common())

    return {"model": str(model), "exported": count(exported), "optimized": count(optimized)}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("onnx", help="export a checkpoint (or the GPM baseline) to ONNX")
    e.add_argument("--checkpoint")
    e.add_argument("--gpm", action="store_true", help="the general perceptual metric (random AlexNet)")
    e.add_argument("--seed", type=int, default=0, help="GPM weight seed")
    e.add_argument("--out", required=True)
    q = sub.add_parser("int8", help="static int8 quantization (QDQ, per-channel, u8 activations)")
    q.add_argument("--fp32", required=True)
    q.add_argument("--calib", required=True, help=".glmd of windows NOT used for training")
    q.add_argument("--windows", type=int, default=DEFAULT_CALIB_WINDOWS)
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--scenes", help="calibrate on these scenes only (FIRST-LAST)")
    q.add_argument(
        "--ops",
        default=",".join(DEFAULT_QUANTIZED_OPS or ()),
        help="comma-separated operator types to quantize ('' = all ORT can)",
    )
    q.add_argument("--out", required=True)
    r = sub.add_parser("parity", help="fp32 vs int8 report")
    r.add_argument("--fp32", required=True)
    r.add_argument("--int8", required=True)
    r.add_argument("--data", required=True)
    r.add_argument("--windows", type=int, default=0)
    r.add_argument("--scenes", help="report on these scenes only (FIRST-LAST), e.g. not the calibration ones")
    r.add_argument("--out", help="write the report as JSON here too")
    f = sub.add_parser("reference", help="prepared inputs and scores of one record (Rust parity test)")
    f.add_argument("--model", required=True)
    f.add_argument("--data", required=True)
    f.add_argument("--window", type=int, default=0)
    f.add_argument("--out", required=True)
    o = sub.add_parser("ops", help="operator counts before and after ONNX Runtime's optimizer")
    o.add_argument("--model", required=True)
    args = p.parse_args(argv)
    if args.cmd == "ops":
        print(json.dumps(op_counts(Path(args.model)), indent=1))
    elif args.cmd == "reference":
        print(json.dumps(reference(Path(args.model), MetricData(args.data), args.window, Path(args.out))))
    elif args.cmd == "onnx":
        if args.gpm == bool(args.checkpoint):
            p.error("give exactly one of --checkpoint and --gpm")
        model = GeneralPerceptualMetric(args.seed) if args.gpm else load_checkpoint(args.checkpoint)[0]
        print(export_onnx(model, Path(args.out)))
    elif args.cmd == "int8":
        calib = MetricData(args.calib)
        pool = scene_range(args.scenes, calib)
        ops = tuple(o for o in args.ops.split(",") if o) or None
        print(quantize_int8(Path(args.fp32), calib, Path(args.out), args.windows, args.seed, pool, ops))
    else:
        data = MetricData(args.data)
        report = parity(Path(args.fp32), Path(args.int8), data, args.windows, scene_range(args.scenes, data))
        text = json.dumps(report, indent=1)
        print(text)
        if args.out:
            Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
