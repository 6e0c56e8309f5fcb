"""The reader against the Rust-written fixture (src/metric/data/tests.rs writes both files)."""

import json

import numpy as np
import pytest
from conftest import DATA, FIXTURE

from glint_metric.data import MetricData


def test_reads_the_rust_fixture_exactly():
    data = MetricData(FIXTURE)
    h = data.header
    assert (h["format"], h["version"], h["variant"], h["pose_source"]) == ("glint-metric-data", 1, "multi", "gt")
    assert (data.window_px, data.samples) == (70, 5)
    assert [p["name"] for p in h["planes"]] == ["gray", "depth", "shade"]
    expect = json.loads((DATA / "fixture_expect.json").read_text())
    assert len(data) == len(expect) == h["records"]
    for i, ex in enumerate(expect):
        w = data.window(i)
        assert (w.meta["x0"], w.meta["y0"]) == (ex["x0"], ex["y0"])
        assert w.gray.shape == (70, 70) and w.depth.shape == (5, 70, 70) and w.shade.shape == (5, 70, 70)
        assert int(w.gray.astype(np.uint64).sum()) == ex["gray_sum"]
        assert [int(d.astype(np.uint64).sum()) for d in w.depth] == ex["depth_sums"]
        assert [int(s.astype(np.uint64).sum()) for s in w.shade] == ex["shade_sums"]
        assert [int(d.ravel()[d.size // 2 + 35]) for d in w.depth] == ex["depth_center"]
        assert data.e_m[i].tolist() == ex["e_m"]
        # Sample 0 is T0 itself; background agrees between depth and shading.
        assert data.e_m[i, 0] == 0.0 and w.meta["samples"][0]["target"] is None
        assert np.array_equal(w.depth == 0, w.shade == 0)


def test_damaged_files_are_rejected_naming_the_problem(tmp_path):
    raw = FIXTURE.read_bytes()
    bad = tmp_path / "bad.glmd"
    bad.write_bytes(b"PNG" + raw[3:])
    with pytest.raises(ValueError, match="magic"):
        MetricData(bad)
    bad.write_bytes(raw[:-7])
    with pytest.raises(ValueError, match="truncated"):
        MetricData(bad)
