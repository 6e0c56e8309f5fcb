"""ONNX export, static int8 quantization, the fp32/int8 parity report and the Rust parity
test's reference of the segmenter (issue #17).

    python -m glint_segment.export onnx --checkpoint runs/seg/model.pt --out segment_fp32.onnx
    python -m glint_segment.export int8 --fp32 segment_fp32.onnx --calib DIR --images 16 --seed 0 --out segment_int8.onnx
    python -m glint_segment.export parity --fp32 segment_fp32.onnx --int8 segment_int8.onnx --data DIR --images 8 --out parity.json
    python -m glint_segment.export reference --model segment_fp32.onnx --rgb RGB.png --depth DEPTH.png --depth-scale 0.1 --out DIR
    python -m glint_segment.export time --model segment_int8.onnx --threads 2

The ONNX graph has the contract's names and FIXED shapes (``training/segment_io.json``):
input ``rgbd`` float32 [1, 5, 360, 640]; outputs ``foreground`` and ``center`` [1, 1, 180, 320],
``offset`` [1, 2, 180, 320]; opset 17. int8 as the metric's (``glint_metric.export``):
``quant_pre_process``, then ``quantize_static`` in QDQ format with per-channel s8 weights and
u8 activations, MinMax-calibrated on prepared frames of a dataset not used for training.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch

from . import data as segdata
from .evaluate import MaskAp, pair_iou
from .io import IO, decode, depth_from_png, prepare
from .train import load_checkpoint

#: Calibration frames used by default.
DEFAULT_CALIB_IMAGES = 16
#: Operators quantized to int8 (None = every operator ORT can quantize).
DEFAULT_QUANTIZED_OPS: tuple[str, ...] | None = ("Conv",)
#: Timed runs (after one warm-up) of ``time``.
DEFAULT_TIMING_RUNS = 10


def export_onnx(model: torch.nn.Module, out: Path) -> Path:
    """Exports ``model(rgbd) -> (foreground, center, offset)`` with the contract's names and
    fixed shapes; checks the graph."""
    model = model.eval().cpu()
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(
        model,
        (torch.zeros(*IO.input_shape),),
        str(out),
        input_names=[IO.input_name],
        output_names=list(IO.output_names),
        opset_version=IO.opset,
        dynamo=False,
    )
    m = onnx.load(str(out))
    onnx.checker.check_model(m)
    check_contract(m)
    return out


def dims(value_info) -> list:
    return [d.dim_param or d.dim_value for d in value_info.type.tensor_type.shape.dim]


def check_contract(m: onnx.ModelProto) -> None:
    """Raises unless the graph's inputs/outputs are the contract's names and shapes."""
    g = m.graph
    got_in = [(i.name, dims(i)) for i in g.input]
    got_out = [(o.name, dims(o)) for o in g.output]
    want_in = [(IO.input_name, list(IO.input_shape))]
    want_out = [(n, list(IO.output_shapes[n])) for n in IO.output_names]
    if got_in != want_in or got_out != want_out:
        raise ValueError(f"graph I/O {got_in} -> {got_out}, contract {want_in} -> {want_out}")


def session(path, threads: int = 1) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def run(sess: ort.InferenceSession, x: np.ndarray):
    """(foreground, center, offset) of one prepared input [5, 360, 640] or [1, 5, 360, 640]."""
    x = np.ascontiguousarray(np.asarray(x, dtype=np.float32).reshape(IO.input_shape))
    return sess.run(list(IO.output_names), {IO.input_name: x})


def pick(frames, n: int, seed: int):
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(frames), size=min(n, len(frames)), replace=False))
    return [frames[int(i)] for i in idx]


class CalibrationReader:
    """``onnxruntime.quantization.CalibrationDataReader`` over prepared frames."""

    def __init__(self, frames):
        self.frames, self.at = list(frames), 0

    def get_next(self):
        if self.at >= len(self.frames):
            return None
        self.at += 1
        return {IO.input_name: self.frames[self.at - 1].x.astype(np.float32)[None]}

    def rewind(self):
        self.at = 0


def quantize_int8(fp32: Path, frames, out: Path, op_types=DEFAULT_QUANTIZED_OPS) -> Path:
    """Static int8 (module docs), calibrated on ``frames`` (``data.Frame``)."""
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    with tempfile.TemporaryDirectory() as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(fp32), str(pre))
        quantize_static(
            str(pre),
            str(out),
            CalibrationReader(frames),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
            op_types_to_quantize=list(op_types) if op_types else None,
        )
    check_contract(onnx.load(str(out)))
    return out


def parity(fp32: Path, int8: Path, frames) -> dict:
    """int8 vs fp32 on prepared frames (with GT): output deviations, decoded-mask agreement
    (instance counts, mean best IoU of fp32's instances among int8's), AP of both."""
    a_s, b_s = session(fp32), session(int8)
    dev = {n: [] for n in IO.output_names}
    same_count, agree, ap_a, ap_b = 0, [], MaskAp(), MaskAp()
    for f in frames:
        h, w = f.gt_full.shape
        a, b = run(a_s, f.x), run(b_s, f.x)
        for n, x, y in zip(IO.output_names, a, b):
            dev[n].append(np.abs(x - y))
        ma, sa = decode(*a, w, h)
        mb, sb = decode(*b, w, h)
        same_count += int(len(sa) == len(sb))
        iou, _, _ = pair_iou(np.where(ma == 0xFFFFFFFF, -1, ma.astype(np.int64)), mb)
        agree += [float(r.max()) if iou.shape[1] else 0.0 for r in iou]
        ap_a.add(f.gt_full, f.ignored, ma, sa)
        ap_b.add(f.gt_full, f.ignored, mb, sb)
    out = {"images": len(frames)}
    for n, d in dev.items():
        d = np.concatenate([x.ravel() for x in d])
        out[f"{n}_max_abs_diff"] = float(d.max())
        out[f"{n}_mean_abs_diff"] = float(d.mean())
    out["same_instance_count_fraction"] = same_count / max(1, len(frames))
    out["fp32_instances_mean_best_iou_in_int8"] = float(np.mean(agree)) if agree else 0.0
    out["fp32"] = ap_a.report()
    out["int8"] = ap_b.report()
    return out


def reference(model: Path, rgb_png: Path, depth_png: Path, depth_scale: float, out: Path, threads: int = 1) -> dict:
    """The Python side of the Rust parity test: raw little-endian ``input.f32`` [5, 360, 640],
    ``foreground.f32`` / ``center.f32`` [180, 320], ``offset.f32`` [2, 180, 320] (onnxruntime,
    ``threads`` intra-op threads), ``masks.u32`` [H, W] (decoded) and ``meta.json``."""
    from PIL import Image

    rgb = np.array(Image.open(rgb_png).convert("RGB"))
    depth = depth_from_png(np.array(Image.open(depth_png)), depth_scale)
    h, w = depth.shape
    x = prepare(rgb, depth)
    fg, ce, of = run(session(model, threads), x)
    mask, scores = decode(fg, ce, of, w, h)
    out.mkdir(parents=True, exist_ok=True)
    x.astype("<f4").tofile(out / "input.f32")
    fg.astype("<f4").tofile(out / "foreground.f32")
    ce.astype("<f4").tofile(out / "center.f32")
    of.astype("<f4").tofile(out / "offset.f32")
    mask.astype("<u4").tofile(out / "masks.u32")
    meta = {"width": w, "height": h, "instances": int(len(scores)), "scores": [float(s) for s in scores]}
    (out / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    return {**meta, "out": str(out)}


def timing(model: Path, threads: int, runs: int = DEFAULT_TIMING_RUNS) -> dict:
    """Median onnxruntime seconds per frame (network only) on a zero input."""
    sess = session(model, threads)
    x = np.zeros(IO.input_shape, dtype=np.float32)
    run(sess, x)
    t = []
    for _ in range(runs):
        t0 = time.perf_counter()
        run(sess, x)
        t.append(time.perf_counter() - t0)
    return {"model": str(model), "threads": threads, "median_s": float(np.median(t)), "min_s": float(np.min(t))}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("onnx", help="export a checkpoint to ONNX (fixed shapes)")
    e.add_argument("--checkpoint", required=True)
    e.add_argument("--out", required=True)
    q = sub.add_parser("int8", help="static int8 quantization (QDQ, per-channel, u8 activations)")
    q.add_argument("--fp32", required=True)
    q.add_argument("--calib", required=True, help="BOP dataset NOT used for training")
    q.add_argument("--images", type=int, default=DEFAULT_CALIB_IMAGES)
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--ops", default=",".join(DEFAULT_QUANTIZED_OPS or ()), help="operator types to quantize ('' = all ORT can)")
    q.add_argument("--out", required=True)
    r = sub.add_parser("parity", help="fp32 vs int8 report")
    r.add_argument("--fp32", required=True)
    r.add_argument("--int8", required=True)
    r.add_argument("--data", required=True, help="BOP dataset (e.g. not the calibration frames)")
    r.add_argument("--images", type=int, default=0, help="first N images (0 = all)")
    r.add_argument("--out", help="write the report as JSON here too")
    f = sub.add_parser("reference", help="prepared input, outputs and decoded masks of one frame (Rust parity test)")
    f.add_argument("--model", required=True)
    f.add_argument("--rgb", required=True, help="RGB PNG")
    f.add_argument("--depth", required=True, help="uint16 depth PNG")
    f.add_argument("--depth-scale", type=float, required=True, help="mm per depth unit (BOP depth_scale)")
    f.add_argument("--threads", type=int, default=1)
    f.add_argument("--out", required=True)
    t = sub.add_parser("time", help="onnxruntime time per frame")
    t.add_argument("--model", required=True)
    t.add_argument("--threads", type=int, default=1)
    t.add_argument("--runs", type=int, default=DEFAULT_TIMING_RUNS)
    args = p.parse_args(argv)
    if args.cmd == "onnx":
        print(export_onnx(load_checkpoint(args.checkpoint)[0], Path(args.out)))
    elif args.cmd == "int8":
        frames = pick(segdata.load_dataset(args.calib), args.images, args.seed)
        ops = tuple(o for o in args.ops.split(",") if o) or None
        print(quantize_int8(Path(args.fp32), frames, Path(args.out), ops))
    elif args.cmd == "parity":
        frames = segdata.load_dataset(args.data, with_gt=True)
        frames = frames[: args.images] if args.images else frames
        text = json.dumps(parity(Path(args.fp32), Path(args.int8), frames), indent=1)
        print(text)
        if args.out:
            Path(args.out).write_text(text + "\n")
    elif args.cmd == "reference":
        print(json.dumps(reference(Path(args.model), Path(args.rgb), Path(args.depth), args.depth_scale, Path(args.out), args.threads)))
    else:
        print(json.dumps(timing(Path(args.model), args.threads, args.runs)))


if __name__ == "__main__":
    main()
