"""The pinned contract ``training/segment_io.json`` of the learned instance segmenter (issue
#17; also compiled into glint by ``src/segment/io.rs``): the model's input/output names and
shapes, the frame preparation (``prepare``) and the centre-offset decoding (``decode``).

Both are written literally after the contract's text, in the dtype and order it names, so the
Rust side can reproduce them bit for bit (``tests/`` compares against ``export reference``):

* ``prepare``: integer block sums for the colour, float32 ``s / n / 255 - 0.5``; float64 sums
  of the valid depths of a block in row-major order (the block's (dy, dx) offsets are visited
  row by row, each adding a whole array), the median-block reference ``(n - 1) // 2``, then
  ``float32((d - ref) / scale_m)``.
* ``decode``: foreground logit > threshold; peaks by a clipped (2r+1)² max window with the
  raster-index tie rule; float32 voting (subtract, square, add) to the nearest peak within
  ``max_vote_distance_px``; the largest 4-connected fragment of each instance (ties: the
  fragment whose first raster pixel comes first), ``min_pixels``; nearest mapping to the full
  frame; ids in raster order of the first frame pixel.

Thresholds are compared in float32 (the outputs' dtype): for 0.1 this equals comparing with
the float64 value, since float32(0.1) > 0.1 and no float32 lies between them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SEGMENT_IO_PATH = Path(__file__).resolve().parent.parent / "segment_io.json"
FORMAT = "glint-segment-io"
VERSION = 1
#: Background label of a decoded mask map.
NO_INSTANCE = np.uint32(0xFFFFFFFF)
#: Channels of the prepared input, in order.
CHANNELS = ("r", "g", "b", "depth", "valid")
#: Millimetres per metre (a BOP depth PNG's ``depth_scale`` is in mm per unit).
MM_PER_M = 1000.0


@dataclass(frozen=True)
class SegmentIo:
    """The parsed contract."""

    raw: dict
    opset: int
    input_name: str
    input_shape: tuple[int, ...]
    output_names: tuple[str, str, str]  # foreground, center, offset
    output_shapes: dict
    width: int  # prepared input
    height: int
    rgb_offset: np.float32
    depth_scale_m: float
    out_width: int
    out_height: int
    foreground_logit_threshold: np.float32
    center_threshold: np.float32
    nms_radius: int
    max_instances: int
    max_vote_distance_px: np.float32
    min_pixels: int

    @property
    def foreground_output(self) -> str:
        return self.output_names[0]

    @property
    def center_output(self) -> str:
        return self.output_names[1]

    @property
    def offset_output(self) -> str:
        return self.output_names[2]


def load(path: Path = SEGMENT_IO_PATH) -> SegmentIo:
    """Reads and checks the contract."""
    raw = json.loads(Path(path).read_text())
    if raw.get("format") != FORMAT or raw.get("version") != VERSION:
        raise ValueError(f"{path}: not {FORMAT} version {VERSION}")
    model, prep, dec = raw["model"], raw["prepare"], raw["decode"]
    (inp,) = model["inputs"]
    w, h = int(prep["width"]), int(prep["height"])
    if inp["dtype"] != "float32" or inp["shape"] != [1, len(CHANNELS), h, w] or tuple(inp["channels"]) != CHANNELS:
        raise ValueError(f"{path}: input is not float32 [1, 5, {h}, {w}] {CHANNELS}")
    ow, oh = int(dec["output_width"]), int(dec["output_height"])
    outs = {o["name"]: tuple(o["shape"]) for o in model["outputs"]}
    names = tuple(o["name"] for o in model["outputs"])
    want = {names[0]: (1, 1, oh, ow), names[1]: (1, 1, oh, ow), names[2]: (1, 2, oh, ow)}
    if len(names) != 3 or outs != want or any(o["dtype"] != "float32" for o in model["outputs"]):
        raise ValueError(f"{path}: outputs are not foreground/center [1,1,{oh},{ow}], offset [1,2,{oh},{ow}]")
    return SegmentIo(
        raw=raw,
        opset=int(model["opset"]),
        input_name=inp["name"],
        input_shape=tuple(inp["shape"]),
        output_names=names,
        output_shapes=outs,
        width=w,
        height=h,
        rgb_offset=np.float32(prep["rgb"]["offset"]),
        depth_scale_m=float(prep["depth"]["scale_m"]),
        out_width=ow,
        out_height=oh,
        foreground_logit_threshold=np.float32(dec["foreground_logit_threshold"]),
        center_threshold=np.float32(dec["center_threshold"]),
        nms_radius=int(dec["nms_radius"]),
        max_instances=int(dec["max_instances"]),
        max_vote_distance_px=np.float32(dec["max_vote_distance_px"]),
        min_pixels=int(dec["min_pixels"]),
    )


IO = load()


def block_edges(size: int, cells: int) -> np.ndarray:
    """Block boundaries: cell i covers source [e[i], e[i + 1]) with e[i] = floor(i * size / cells)."""
    return (np.arange(cells + 1, dtype=np.int64) * size) // cells


def depth_from_png(raw_u16: np.ndarray, depth_scale: float) -> np.ndarray:
    """A BOP depth PNG as metres: float32(raw) * float32(depth_scale / 1000), as glint's BOP
    reader (``src/bop/png.rs`` ``decode_depth_png``) computes it."""
    return np.asarray(raw_u16).astype(np.float32) * np.float32(float(depth_scale) / MM_PER_M)


def prepare(rgb_u8: np.ndarray, depth_m: np.ndarray, io: SegmentIo = IO) -> np.ndarray:
    """The network input float32 [5, height, width] of an RGB8 [H, W, 3] frame and its depth
    (float32 metres [H, W], 0 = missing), exactly as the contract's ``prepare`` section."""
    rgb_u8 = np.asarray(rgb_u8)
    depth_m = np.asarray(depth_m, dtype=np.float32)
    h, w = depth_m.shape
    if rgb_u8.shape != (h, w, 3) or rgb_u8.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8 [{h}, {w}, 3], got {rgb_u8.dtype} {rgb_u8.shape}")
    if w < io.width or h < io.height:
        raise ValueError(f"frame {w}x{h} is smaller than the input {io.width}x{io.height}")
    xe, ye = block_edges(w, io.width), block_edges(h, io.height)
    bw, bh = np.diff(xe), np.diff(ye)
    out = np.zeros((len(CHANNELS), io.height, io.width), dtype=np.float32)
    # Colour: integer block sums, then float32 divide, divide, subtract.
    s = np.add.reduceat(np.add.reduceat(rgb_u8.astype(np.int64), ye[:-1], axis=0), xe[:-1], axis=1)
    n = (bh[:, None] * bw[None, :]).astype(np.float32)
    for c in range(3):
        out[c] = s[:, :, c].astype(np.float32) / n / np.float32(255.0) - io.rgb_offset
    # Depth: float64 sums of the valid values, the block's offsets in row-major order.
    d64 = depth_m.astype(np.float64)
    total = np.zeros((io.height, io.width), dtype=np.float64)
    count = np.zeros((io.height, io.width), dtype=np.int64)
    for dy in range(int(bh.max())):
        rows = ye[:-1] + dy
        row_ok = rows < ye[1:]
        rows = np.minimum(rows, h - 1)
        for dx in range(int(bw.max())):
            cols = xe[:-1] + dx
            col_ok = cols < xe[1:]
            cols = np.minimum(cols, w - 1)
            v = d64[rows][:, cols]
            ok = (v > 0) & row_ok[:, None] & col_ok[None, :]
            total += np.where(ok, v, 0.0)  # adding +0.0 leaves a sum of non-negatives unchanged
            count += ok
    valid = count > 0
    if valid.any():
        d = total[valid] / count[valid]
        ref = np.sort(d)[(d.size - 1) // 2]
        out[3][valid] = ((d - ref) / io.depth_scale_m).astype(np.float32)
    out[4] = valid.astype(np.float32)
    return out


def _peaks(center: np.ndarray, io: SegmentIo) -> tuple[np.ndarray, np.ndarray]:
    """Peak rows and columns (decode step 2), in the contract's order, at most max_instances."""
    oh, ow = center.shape
    r = io.nms_radius
    pad = np.full((oh + 2 * r, ow + 2 * r), -np.inf, dtype=np.float32)
    pad[r : r + oh, r : r + ow] = center
    peak = center >= io.center_threshold
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dy == 0 and dx == 0:
                continue
            q = pad[r + dy : r + dy + oh, r + dx : r + dx + ow]
            peak &= center >= q
            if dy < 0 or (dy == 0 and dx < 0):  # q comes first in raster order
                peak &= center != q
    ys, xs = np.nonzero(peak)
    raster = ys * ow + xs
    order = np.lexsort((raster, -center[ys, xs]))[: io.max_instances]
    return ys[order], xs[order]


def _components(lab: np.ndarray) -> np.ndarray:
    """4-connected components of equal non-negative labels: each pixel's component root (the
    raster index of the component's first pixel), -1 where ``lab`` < 0. Union-find with
    hooking onto the smaller root and full path compression, vectorized."""
    h, w = lab.shape
    flat = lab.ravel()
    n = flat.size
    idx = np.arange(n, dtype=np.int64)
    horiz = (idx % w < w - 1)[: n - 1] & (flat[:-1] >= 0) & (flat[:-1] == flat[1:])
    vert = (flat[:-w] >= 0) & (flat[:-w] == flat[w:])
    a = np.concatenate([idx[:-1][horiz], idx[:-w][vert]])
    b = np.concatenate([a[: int(horiz.sum())] + 1, a[int(horiz.sum()) :] + w])
    parent = idx.copy()
    while True:
        while True:
            nxt = parent[parent]
            if np.array_equal(nxt, parent):
                break
            parent = nxt
        ra, rb = parent[a], parent[b]
        diff = ra != rb
        if not diff.any():
            break
        np.minimum.at(parent, np.maximum(ra, rb)[diff], np.minimum(ra, rb)[diff])
    return np.where(flat >= 0, parent, -1).reshape(h, w)


def decode_output(foreground: np.ndarray, center: np.ndarray, offset: np.ndarray, io: SegmentIo = IO):
    """Decode steps 1-5 at output resolution: (labels int64 [oh, ow], peak index or -1 after
    fragment removal and min_pixels; peak rows; peak columns; scores float32 per peak)."""
    fg = np.asarray(foreground, dtype=np.float32).reshape(io.out_height, io.out_width)
    ce = np.asarray(center, dtype=np.float32).reshape(io.out_height, io.out_width)
    of = np.asarray(offset, dtype=np.float32).reshape(2, io.out_height, io.out_width)
    py, px = _peaks(ce, io)
    lab = np.full(fg.shape, -1, dtype=np.int64)
    scores = ce[py, px]
    if py.size == 0:
        return lab, py, px, scores
    ys, xs = np.nonzero(fg > io.foreground_logit_threshold)  # raster order
    cx = xs.astype(np.float32) + of[0, ys, xs]
    cy = ys.astype(np.float32) + of[1, ys, xs]
    ex = cx[:, None] - px.astype(np.float32)[None, :]
    ey = cy[:, None] - py.astype(np.float32)[None, :]
    d2 = ex * ex + ey * ey  # float32: subtract, square, add
    k = np.argmin(d2, axis=1)  # ties: smallest k
    near = d2[np.arange(k.size), k] <= io.max_vote_distance_px * io.max_vote_distance_px
    lab[ys[near], xs[near]] = k[near]
    # Fragments: keep each peak's largest 4-connected component (ties: first raster pixel).
    root = _components(lab)
    roots, size = np.unique(root[root >= 0], return_counts=True)
    kk = lab.ravel()[roots]
    best = np.lexsort((roots, -size, kk))
    first = np.ones(best.size, dtype=bool)
    first[1:] = kk[best][1:] != kk[best][:-1]
    keep_root, keep_size = roots[best][first], size[best][first]
    keep_root = keep_root[keep_size >= io.min_pixels]
    lab = np.where(np.isin(root, keep_root), lab, -1)
    return lab, py, px, scores


def decode(foreground, center, offset, width: int, height: int, io: SegmentIo = IO):
    """The contract's ``decode``: (mask_map uint32 [height, width] with NO_INSTANCE as
    background and ids 0, 1, ... in raster order of each instance's first frame pixel;
    scores float32 [instances], the centre value at each instance's peak, by id)."""
    lab, _, _, scores = decode_output(foreground, center, offset, io)
    u = (np.arange(width, dtype=np.int64) * io.out_width) // width
    v = (np.arange(height, dtype=np.int64) * io.out_height) // height
    full = lab[v][:, u].ravel()
    present, first = np.unique(full, return_index=True)
    first, present = first[present >= 0], present[present >= 0]
    order = np.argsort(first, kind="stable")
    peaks = present[order]  # peak index of id 0, 1, ...
    table = np.full(int(lab.max()) + 2 if lab.size else 1, NO_INSTANCE, dtype=np.uint32)
    table[peaks] = np.arange(peaks.size, dtype=np.uint32)
    mask = table[full].reshape(height, width)  # full == -1 reads the last entry: NO_INSTANCE
    return mask, scores[peaks].astype(np.float32)
