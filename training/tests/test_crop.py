"""Crop preparation as the contract defines it."""

import numpy as np
from conftest import FIXTURE

from glint_metric import crop
from glint_metric.data import MetricData
from glint_metric.io import IO


def test_resize_at_the_network_size_is_the_identity_and_upsampling_interpolates():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2, 128, 128)).astype(np.float32)
    assert np.array_equal(crop.resize(x, 128), x)
    # 2 px -> 4 px, half-pixel centres: src = (o + 0.5) / 2 - 0.5 = -0.25, 0.25, 0.75, 1.25.
    a = np.array([[0.0, 4.0]], dtype=np.float32).repeat(2, axis=0)
    out = crop.resize(a, 4)
    assert out[0].tolist() == [0.0, 1.0, 3.0, 4.0]
    assert out.dtype == np.float32


def test_sharpen_keeps_flat_regions_and_clips():
    flat = np.full((5, 5), 77, dtype=np.uint8)
    assert np.array_equal(crop.sharpen(flat), flat)
    dot = np.zeros((5, 5), dtype=np.uint8)
    dot[2, 2] = 100
    s = crop.sharpen(dot)
    assert s[2, 2] == 255 and s[1, 2] == 0 and s[0, 0] == 0


def test_depth_normalization_is_relative_to_the_render_median():
    d = 0.05
    q = np.zeros((1, 3, 3), dtype=np.uint16)
    q[0, 1, :] = [10000, 10010, 10100]  # median element 10010
    v = crop.normalize_depth(q, d)
    k = np.float32(IO.depth_unit_m / d)
    assert v[0, 0, 0] == IO.depth_background
    assert v[0, 1, 1] == np.float32(0.5)
    assert v[0, 1, 0] == np.float32(10) * k + np.float32(0.5)  # nearer -> larger
    assert v[0, 1, 2] == np.float32(-90) * k + np.float32(0.5)


def test_prepared_fixture_windows_have_the_contract_shapes_and_ranges():
    data = MetricData(FIXTURE)
    w = data.window(0)
    r = crop.prepare_render(w.depth, w.shade, data.diameter_m)
    g = crop.prepare_image(w.gray)
    assert r.shape == (5, 2, 128, 128) and g.shape == (2, 128, 128)
    assert r.dtype == np.float32 and g.dtype == np.float32
    assert r.min() >= -1.0 and r.max() <= 1.0 and g.min() >= -1.0 and g.max() <= 1.0
    assert IO.window_px(data.diameter_m) == data.window_px
