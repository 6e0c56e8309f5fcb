"""The segmenter contract (training/segment_io.json): prepare() against hand-computed values
and a literal per-block reference, decode() on hand-made network outputs."""

import numpy as np
import pytest

from glint_segment import io
from glint_segment.io import IO, NO_INSTANCE, decode, depth_from_png, prepare

OW, OH = IO.out_width, IO.out_height


def test_contract_fields():
    assert IO.input_name == "rgbd" and IO.input_shape == (1, 5, 360, 640)
    assert IO.output_names == ("foreground", "center", "offset")
    assert (OW, OH) == (320, 180) and IO.nms_radius == 3 and IO.min_pixels == 12


def test_prepare_hand_computed_1280x720():
    h, w = 720, 1280
    rgb = np.zeros((h, w, 3), dtype=np.uint8)
    rgb[0, 0] = (255, 0, 10)  # block (0, 0) holds 4 pixels: sums 255, 0, 10
    rgb[0, 1] = (0, 0, 1)
    depth = np.zeros((h, w), dtype=np.float32)
    depth[:, : w // 2] = 1.0  # left half 1.0 m: 320 x 360 valid blocks
    depth[:, w // 2 :] = 0.5  # right half 0.5 m
    depth[0, 0] = 0.0  # block (0, 0): 3 valid values of 1.0
    depth[2:4, 2:4] = 0.0  # block (1, 1): no valid value
    depth[4, 4], depth[4, 5], depth[5, 4], depth[5, 5] = 0.9, 1.0, 1.0, 0.0  # block (2, 2)
    x = prepare(rgb, depth)
    assert x.shape == (5, 360, 640) and x.dtype == np.float32
    assert x[0, 0, 0] == np.float32(255) / np.float32(4) / np.float32(255) - np.float32(0.5)  # -0.25
    assert x[2, 0, 0] == np.float32(11) / np.float32(4) / np.float32(255) - np.float32(0.5)
    assert x[1, 5, 5] == np.float32(-0.5)
    # n = 640 x 360 - 1 valid blocks, 320 x 360 of them 0.5 (right half), the others ~1.0:
    # element (n - 1) // 2 = 115199 of the ascending means is the last 0.5 block, so ref = 0.5.
    assert x[3, 0, 0] == np.float32((1.0 - 0.5) / 0.1) and x[4, 0, 0] == 1.0
    assert x[3, 1, 1] == 0.0 and x[4, 1, 1] == 0.0
    d = (np.float64(np.float32(0.9)) + 1.0 + 1.0) / 3.0
    assert x[3, 2, 2] == np.float32((d - 0.5) / 0.1)
    assert x[3, 0, 600] == 0.0 and x[4, 0, 600] == 1.0
    assert x[4].sum() == 640 * 360 - 1


def literal_block(rgb, depth, bx, by, ref):
    """The contract's text for one block, with Python floats (float64) and scalars."""
    h, w = depth.shape
    x0, x1 = bx * w // 640, (bx + 1) * w // 640
    y0, y1 = by * h // 360, (by + 1) * h // 360
    n = (x1 - x0) * (y1 - y0)
    col = [np.float32(int(rgb[y0:y1, x0:x1, c].astype(np.int64).sum())) / np.float32(n) / np.float32(255.0) - np.float32(0.5) for c in range(3)]
    total, count = 0.0, 0
    for yy in range(y0, y1):
        for xx in range(x0, x1):
            if depth[yy, xx] > 0:
                total += float(depth[yy, xx])
                count += 1
    dv = np.float32((total / count - ref) / 0.1) if count else np.float32(0.0)
    return col, dv, np.float32(1.0 if count else 0.0), (total / count if count else None)


def test_prepare_matches_a_literal_reference_on_uneven_blocks():
    rng = np.random.default_rng(3)
    h, w = 500, 1000  # blocks of 1-2 rows and 1-2 columns
    rgb = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 1.2, size=(h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.3] = 0.0
    x = prepare(rgb, depth)
    edges_x, edges_y = io.block_edges(w, 640), io.block_edges(h, 360)
    assert edges_x[-1] == w and set(np.diff(edges_x)) == {1, 2} and set(np.diff(edges_y)) == {1, 2}
    # the reference value: recompute all block means literally in vectorised float64 is what
    # prepare does; check a handful of blocks literally with prepare's own ref recovered.
    valid = x[4] > 0
    for by, bx in [(0, 0), (1, 1), (180, 333), (359, 639), (200, 1), (77, 638)]:
        _, _, v, d = literal_block(rgb, depth, bx, by, 0.0)
        assert x[4, by, bx] == v
        col, _, _, _ = literal_block(rgb, depth, bx, by, 0.0)
        assert [x[c, by, bx] for c in range(3)] == col
    # every block's float64 mean, literally, gives the median reference
    ds = []
    for by in range(0, 360, 7):
        for bx in range(0, 640, 13):
            ds.append((by, bx, literal_block(rgb, depth, bx, by, 0.0)[3]))
    allmeans = []
    ye, xe = edges_y, edges_x
    d64 = depth.astype(np.float64)
    for by in range(360):
        rows = d64[ye[by] : ye[by + 1]]
        for bx in range(640):
            blk = rows[:, xe[bx] : xe[bx + 1]].ravel()
            t, c = 0.0, 0
            for val in blk:
                if val > 0:
                    t += float(val)
                    c += 1
            if c:
                allmeans.append(t / c)
    ref = sorted(allmeans)[(len(allmeans) - 1) // 2]
    for by, bx, d in ds:
        if d is not None:
            assert x[3, by, bx] == np.float32((d - ref) / 0.1)
    assert valid.sum() == len(allmeans)


def test_prepare_without_depth_and_bad_sizes():
    x = prepare(np.zeros((360, 640, 3), np.uint8), np.zeros((360, 640), np.float32))
    assert not x[3:].any()
    with pytest.raises(ValueError):
        prepare(np.zeros((359, 640, 3), np.uint8), np.zeros((359, 640), np.float32))


def test_depth_from_png():
    raw = np.array([[0, 1, 7777, 65535]], dtype=np.uint16)
    got = depth_from_png(raw, 0.1)
    # float32 product, as glint's BOP reader: float32(raw) * float32(0.1 / 1000).
    want = np.array([np.float32(r) * np.float32(0.1 / 1000.0) for r in raw[0]], dtype=np.float32)
    assert got.dtype == np.float32 and np.array_equal(got[0], want)


# --- decode --------------------------------------------------------------------------------


def outputs():
    return (
        np.full((1, 1, OH, OW), -5.0, np.float32),
        np.zeros((1, 1, OH, OW), np.float32),
        np.zeros((1, 2, OH, OW), np.float32),
    )


def test_two_touching_parts_are_split_by_their_votes():
    fg, ce, of = outputs()
    fg[0, 0, 10:20, 10:30] = 3.0  # one foreground blob, two parts side by side
    ce[0, 0, 15, 14], ce[0, 0, 15, 25] = 0.9, 0.8
    ys, xs = np.mgrid[10:20, 10:30]
    left = xs < 20
    of[0, 0, ys, xs] = np.where(left, 14 - xs, 25 - xs)
    of[0, 1, ys, xs] = 15 - ys
    mask, scores = decode(fg, ce, of, OW, OH)
    assert mask.dtype == np.uint32 and mask.shape == (OH, OW)
    assert set(np.unique(mask)) == {0, 1, NO_INSTANCE}
    assert (mask[10:20, 10:20] == 0).all() and (mask[10:20, 20:30] == 1).all()
    assert np.array_equal(scores, np.float32([0.9, 0.8]))
    # ids follow the first frame pixel, not the score
    ce[0, 0, 15, 14], ce[0, 0, 15, 25] = 0.5, 0.95
    mask2, scores2 = decode(fg, ce, of, OW, OH)
    assert np.array_equal(mask2, mask) and np.array_equal(scores2, np.float32([0.5, 0.95]))


def test_full_resolution_is_the_nearest_output_pixel():
    fg, ce, of = outputs()
    fg[0, 0, 40:50, 60:70] = 1.0
    ce[0, 0, 45, 65] = 0.5
    mask, _ = decode(fg, ce, of, 1280, 720)
    assert mask.shape == (720, 1280)
    assert (mask[160:200, 240:280] == 0).all() and (mask == 0).sum() == 100 * 16
    assert mask[159, 240] == NO_INSTANCE and mask[160, 239] == NO_INSTANCE
    odd, _ = decode(fg, ce, of, 1000, 500)  # u -> floor(u * 320 / 1000)
    u = (np.arange(1000) * 320) // 1000
    v = (np.arange(500) * 180) // 500
    want = ((u[None] >= 60) & (u[None] < 70)) & ((v[:, None] >= 40) & (v[:, None] < 50))
    assert np.array_equal(odd == 0, want)


def test_plateau_peak_is_the_first_raster_pixel_and_thresholds_hold():
    fg, ce, of = outputs()
    fg[0, 0, 50:60, 50:60] = 1.0
    ce[0, 0, 54:56, 54:57] = 0.7  # a 2 x 3 plateau: one peak, at (54, 54)
    ce[0, 0, 100, 100] = np.float32(IO.center_threshold)  # exactly the threshold: a peak
    ce[0, 0, 100, 150] = np.nextafter(IO.center_threshold, np.float32(0))  # just below: none
    lab, py, px, scores = io.decode_output(fg, ce, of)
    assert list(zip(py.tolist(), px.tolist())) == [(54, 54), (100, 100)]
    assert np.array_equal(scores, np.float32([0.7, IO.center_threshold]))
    # a strictly higher value within the window suppresses; one just outside does not
    ce[0, 0, 57, 57] = 0.8  # within 3 of (54, 54)... and of (55, 56)
    _, py, px, _ = io.decode_output(fg, ce, of)
    assert (57, 57) in list(zip(py.tolist(), px.tolist())) and (54, 54) not in list(zip(py.tolist(), px.tolist()))
    ce[0, 0, 57, 57] = 0.0
    ce[0, 0, 54, 58] = 0.8  # 4 columns right of (54, 54): outside its 7x7 window
    _, py, px, _ = io.decode_output(fg, ce, of)
    assert (54, 54) in list(zip(py.tolist(), px.tolist()))


def test_max_instances_keeps_the_highest_peaks():
    fg, ce, of = outputs()
    k = 0
    for y in range(4, OH, 8):
        for x in range(4, OW, 8):
            ce[0, 0, y, x] = 0.2 + 0.7 * ((k * 37) % 101) / 101
            k += 1
    assert k > IO.max_instances
    _, py, px, scores = io.decode_output(fg, ce, of)
    assert len(py) == IO.max_instances
    assert np.all(np.diff(scores) <= 0)
    assert scores[-1] >= np.sort(ce[ce > 0])[::-1][IO.max_instances - 1]


def test_vote_distance_fragments_and_min_pixels():
    fg, ce, of = outputs()
    ce[0, 0, 90, 100] = 0.9
    fg[0, 0, 85:95, 95:105] = 1.0  # 100 px around the peak: kept
    fg[0, 0, 60:62, 100:104] = 1.0  # 8 px, 29 px away with zero offsets: too far, background
    fg[0, 0, 90, 110:113] = 1.0  # 3 px within 16 px but not 4-connected: a dropped fragment
    mask, scores = decode(fg, ce, of, OW, OH)
    assert (mask == 0).sum() == 100 and len(scores) == 1
    assert (mask[60:62, 100:104] == NO_INSTANCE).all() and (mask[90, 110:113] == NO_INSTANCE).all()
    # the far pixels join when their offsets bring the vote within 16 px
    of[0, 1, 60:62, 100:104] = 25.0
    mask, _ = decode(fg, ce, of, OW, OH)
    assert (mask == 0).sum() == 100  # still a separate fragment: removed
    # min_pixels: an instance of 11 pixels is dropped, of 12 kept
    fg, ce, of = outputs()
    ce[0, 0, 20, 20], ce[0, 0, 20, 60] = 0.5, 0.5
    fg[0, 0, 20, 15:26] = 1.0  # 11
    fg[0, 0, 20, 54:66] = 1.0  # 12
    mask, scores = decode(fg, ce, of, OW, OH)
    assert len(scores) == 1 and (mask == 0).sum() == 12 and (mask[20, 54:66] == 0).all()


def test_vote_ties_go_to_the_first_peak_and_equal_fragments_to_the_first():
    fg, ce, of = outputs()
    ce[0, 0, 50, 40], ce[0, 0, 50, 60] = 0.6, 0.9  # peak 0 = (50, 60) (higher), peak 1 = (50, 40)
    fg[0, 0, 44:56, 50] = 1.0  # the column x = 50 (12 px): equidistant from both peaks
    lab, _, _, _ = io.decode_output(fg, ce, of)
    assert (lab[44:56, 50] == 0).all()
    # two equal fragments of one peak: the one whose first raster pixel comes first survives
    fg, ce, of = outputs()
    ce[0, 0, 100, 100] = 0.5
    fg[0, 0, 95:99, 95:100] = 1.0  # 20 px, rows 95-98
    fg[0, 0, 102:106, 101:106] = 1.0  # 20 px, rows 102-105
    lab, _, _, _ = io.decode_output(fg, ce, of)
    assert (lab[95:99, 95:100] == 0).all() and (lab[102:106, 101:106] == -1).all()


def test_no_peak_means_no_instance():
    fg, ce, of = outputs()
    fg[:] = 1.0
    mask, scores = decode(fg, ce, of, 1280, 720)
    assert (mask == NO_INSTANCE).all() and scores.size == 0


def test_components_of_a_spiral():
    lab = np.full((40, 40), -1, np.int64)
    lab[5, 5:35] = 0
    lab[5:35, 34] = 0
    lab[34, 5:35] = 0
    lab[10:35, 5] = 0
    lab[10, 5:30] = 0
    lab[10:30, 29] = 0
    lab[20, 20] = 0  # isolated
    lab[21, 20] = 1  # touching but another label
    root = io._components(lab)
    big = root[5, 5]
    assert big == 5 * 40 + 5 and (root[lab == 0] == big).sum() == (lab == 0).sum() - 1
    assert root[20, 20] == 20 * 40 + 20 and root[21, 20] == 21 * 40 + 20
