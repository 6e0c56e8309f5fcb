"""The segmenter on a tiny generated BOP dataset: targets, a 2-step seeded training run,
ONNX export with the contract's names and fixed shapes, int8 (QDQ), parity report and the
Rust parity test's reference files."""

import json
import math

import numpy as np
import onnx
import pytest
import torch
from segment_fixture import make_dataset

from glint_segment import data, export, train
from glint_segment.io import decode, prepare
from glint_segment.model import CenterOffsetNet


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("bop") / "ds", scenes=1, images=2)


def test_targets_of_the_fixture(dataset):
    frames = data.load_dataset(dataset, with_gt=True, progress=False)
    assert len(frames) == 2
    f = frames[0]
    assert f.x.shape == (5, 360, 640) and f.inst.shape == (180, 320) and f.gt_full.shape == (720, 1280)
    ids = [k for k in np.unique(f.inst) if k >= 0]
    centres = np.argwhere(f.heat >= train.POSITIVE_HEAT)
    assert 1 <= len(centres) <= len(ids)
    for y, x in centres:  # every centre pixel belongs to an instance whose offsets point at it
        mine = f.inst == f.inst[y, x]
        assert abs(float(f.offset[0, y, x])) < 1e-3 and abs(float(f.offset[1, y, x])) < 1e-3
        ys, xs = np.nonzero(mine & f.offset_weight)
        assert np.allclose(xs + f.offset[0, ys, xs].astype(np.float32), x) and np.allclose(ys + f.offset[1, ys, xs].astype(np.float32), y)
    # the targets decode to the GT: perfect foreground/centre/offset give high IoU
    from glint_segment.decode_study import ap_of, perfect_outputs

    assert ap_of([f], [perfect_outputs(f)])["mean_best_iou"] > 0.8


def test_augment_is_seeded_and_flips_offsets(dataset):
    f = data.load_dataset(dataset, progress=False)[0]
    a = data.Augment(5)(f, (96, 160))
    b = data.Augment(5)(f, (96, 160))
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert a[0].shape == (5, 96, 160) and a[1].shape == (48, 80) and a[3].shape == (2, 48, 80)
    aug = data.Augment(0, enabled=False)
    x, fg, heat, off, w = aug(f, None)
    assert np.array_equal(x, f.x.astype(np.float32))
    aug.rng = np.random.default_rng(0)
    fx = aug.flip(x, f.part_in, f.inst, heat, off, w)
    # whichever flips were drawn, offsets still point at the (flipped) centres
    _, _, inst2, heat2, off2, w2 = fx
    for y, xx in np.argwhere(heat2 >= train.POSITIVE_HEAT):
        ys, xs = np.nonzero((inst2 == inst2[y, xx]) & (w2 > 0))
        assert np.allclose(xs + off2[0, ys, xs], xx) and np.allclose(ys + off2[1, ys, xs], y)


def run(dataset, out, seed=0):
    argv = ["--data", str(dataset), "--val", str(dataset), "--out", str(out), "--epochs", "1"]
    argv += ["--steps-per-epoch", "2", "--batch", "2", "--crop", "96x160", "--width", "0.5"]
    argv += ["--seed", str(seed), "--threads", "1"]
    train.main(argv)
    return json.loads((out / "history.json").read_text())


def test_two_steps_are_seeded_and_write_a_checkpoint_and_curve(dataset, tmp_path):
    a = run(dataset, tmp_path / "a")
    assert len(a["train"]["loss"]) == 2 and all(math.isfinite(v) for v in a["train"]["loss"])
    for name in ("model.pt", "loss.png", "history.json"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    assert set(a["val"][0]) >= {"ap50", "ap75", "mean_best_iou", "foreground_iou", "loss_loss"}
    b = run(dataset, tmp_path / "b")
    assert a["train"]["loss"] == b["train"]["loss"]
    model, ck = train.load_checkpoint(tmp_path / "a" / "model.pt")
    assert ck["config"]["width"] == 0.5


def dims(v):
    return [d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim]


def test_export_int8_parity_and_reference(dataset, tmp_path):
    torch.manual_seed(0)
    model = CenterOffsetNet(width=0.5).eval()
    fp32 = export.export_onnx(model, tmp_path / "fp32.onnx")
    g = onnx.load(str(fp32)).graph
    assert [(i.name, dims(i)) for i in g.input] == [("rgbd", [1, 5, 360, 640])]
    assert [(o.name, dims(o)) for o in g.output] == [
        ("foreground", [1, 1, 180, 320]),
        ("center", [1, 1, 180, 320]),
        ("offset", [1, 2, 180, 320]),
    ]
    frames = data.load_dataset(dataset, with_gt=True, progress=False)
    x = frames[0].x.astype(np.float32)[None]
    with torch.no_grad():
        want = [t.numpy() for t in model(torch.from_numpy(x))]
    got = export.run(export.session(fp32), x)
    assert all(np.abs(a - b).max() < 1e-4 for a, b in zip(got, want))
    assert 0 <= got[1].min() and got[1].max() <= 1
    int8 = export.quantize_int8(fp32, frames[:1], tmp_path / "int8.onnx")
    assert {"QuantizeLinear", "DequantizeLinear"} <= {n.op_type for n in onnx.load(str(int8)).graph.node}
    rep = export.parity(fp32, int8, frames)
    assert rep["images"] == 2 and 0 <= rep["center_mean_abs_diff"] <= rep["center_max_abs_diff"]
    assert set(rep["fp32"]) >= {"ap50", "mean_best_iou"}
    scene = dataset / "test" / "000000"
    out = tmp_path / "ref"
    meta = export.reference(fp32, scene / "rgb" / "000000.png", scene / "depth" / "000000.png", 0.1, out)
    assert meta["width"] == 1280 and meta["height"] == 720
    raw = data.load_frame_raw(scene, 0)
    exact = prepare(raw[0], raw[1])  # the cache holds float16 copies
    assert np.array_equal(np.fromfile(out / "input.f32", "<f4"), exact.ravel())
    assert np.abs(exact - x[0]).max() < 2e-3
    fg = np.fromfile(out / "foreground.f32", "<f4").reshape(180, 320)
    ce = np.fromfile(out / "center.f32", "<f4").reshape(180, 320)
    of = np.fromfile(out / "offset.f32", "<f4").reshape(2, 180, 320)
    masks = np.fromfile(out / "masks.u32", "<u4").reshape(720, 1280)
    m2, s2 = decode(fg, ce, of, 1280, 720)
    assert np.array_equal(masks, m2) and meta["instances"] == len(s2)
    assert json.loads((out / "meta.json").read_text())["scores"] == [float(s) for s in s2]


def test_crops_align_input_and_targets_and_find_the_parts():
    ih, iw, oh, ow = 360, 640, 180, 320
    x = np.zeros((5, ih, iw), np.float32)
    x[0], x[1] = np.mgrid[0:ih, 0:iw]  # the input encodes its own row and column
    oy, ox = np.mgrid[0:oh, 0:ow]
    part = np.zeros((ih, iw), bool)
    part[301, 77] = True  # one part pixel, near a corner
    f = data.Frame("grid", x, part, oy.astype(np.int16), ox.astype(np.float16), np.zeros((2, oh, ow), np.float16), np.zeros((oh, ow), bool))
    aug = data.Augment(2, enabled=False)
    on = 0
    for _ in range(40):
        xc, part_c, (inst, heat, _, _) = aug.crop(f, (64, 96))
        y0, x0 = int(xc[0, 0, 0]), int(xc[1, 0, 0])
        assert y0 % 2 == 0 and x0 % 2 == 0 and xc.shape == (5, 64, 96) and inst.shape == (32, 48)
        assert inst[0, 0] == y0 // 2 and heat[0, 0] == x0 // 2  # output crop = input crop / 2
        on += bool(part_c.any())
    assert on >= 40 * data.CROP_ON_PARTS_P * 0.7  # uniform crops would contain it ~2 % of the time
