"""ONNX export with the contract's names and shapes, int8 quantization, parity report."""

import numpy as np
import onnx
import torch
from conftest import FIXTURE

from glint_metric import export
from glint_metric.data import MetricData
from glint_metric.io import IO
from glint_metric.model import GeneralPerceptualMetric, SiameseMetric
from glint_metric.train import window_tensors


def dims(value_info):
    return [d.dim_param or d.dim_value for d in value_info.type.tensor_type.shape.dim]


def test_export_quantize_and_parity(tmp_path):
    torch.manual_seed(0)
    model = SiameseMetric(width=0.125).eval()
    fp32 = export.export_onnx(model, tmp_path / "fp32.onnx")
    g = onnx.load(str(fp32)).graph
    assert [i.name for i in g.input] == [IO.render_input, IO.image_input] == ["render", "image"]
    assert [o.name for o in g.output] == [IO.score_output] == ["score"]
    assert dims(g.input[0])[1:] == [2, 128, 128] and isinstance(dims(g.input[0])[0], str)
    data = MetricData(FIXTURE)
    # ONNX Runtime fp32 equals PyTorch.
    r, im = window_tensors(data, 0)
    feeds = export.window_pairs(data, 0)
    with torch.no_grad():
        want = model(torch.from_numpy(r), torch.from_numpy(np.repeat(im[None], r.shape[0], 0))).numpy()
    got = export.session(fp32).run(["score"], feeds)[0]
    assert np.abs(got - want).max() < 1e-4
    int8 = export.quantize_int8(fp32, data, tmp_path / "int8.onnx", windows=3)
    ops = {n.op_type for n in onnx.load(str(int8)).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    report = export.parity(fp32, int8, data, windows=4)
    assert report["windows"] == 4 and report["samples"] == 4 * data.samples
    assert 0 <= report["mean_abs_diff"] <= report["max_abs_diff"] < 0.2
    assert 0 <= report["winner_changed_fraction"] <= 1


def test_the_general_metric_exports_with_the_same_contract(tmp_path):
    gpm = export.export_onnx(GeneralPerceptualMetric(seed=0), tmp_path / "gpm.onnx")
    feeds = export.window_pairs(MetricData(FIXTURE), 0)
    s = export.session(gpm).run(["score"], feeds)[0]
    assert s.shape == (MetricData(FIXTURE).samples,) and np.all(s <= 0)
