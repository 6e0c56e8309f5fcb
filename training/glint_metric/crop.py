"""Crop preparation: native S x S window planes -> the 128 x 128 float32 network inputs,
exactly as ``training/metric_io.json`` (``crop``) defines it. Every float step is an IEEE
float32 element-wise operation in the contract's order (products first, then sums; no fused
multiply-add), so the Rust side can reproduce the inputs bit for bit."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .io import IO, MetricIo


def sharpen(gray: np.ndarray, io: MetricIo = IO) -> np.ndarray:
    """3x3 integer sharpening of a u8 crop [..., S, S], border replicate, clipped to u8."""
    g = gray.astype(np.int32)
    pad = [(0, 0)] * (g.ndim - 2) + [(1, 1), (1, 1)]
    p = np.pad(g, pad, mode="edge")
    h, w = g.shape[-2:]
    acc = np.zeros_like(g)
    for dy in range(3):
        for dx in range(3):
            k = int(io.sharpen_kernel[dy, dx])
            if k:
                acc += k * p[..., dy : dy + h, dx : dx + w]
    return np.clip(acc, 0, 255).astype(np.uint8)


@lru_cache(maxsize=64)
def resize_taps(src_px: int, dst_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(i0, i1, f, 1 - f) of the half-pixel bilinear resize from src_px to dst_px."""
    o = np.arange(dst_px, dtype=np.float64)
    src = (o + 0.5) * (src_px / dst_px) - 0.5
    src = np.clip(src, 0.0, src_px - 1.0)
    i0 = np.floor(src).astype(np.int64)
    i1 = np.minimum(i0 + 1, src_px - 1)
    f = (src - i0).astype(np.float32)
    return i0, i1, f, (np.float32(1.0) - f).astype(np.float32)


def resize(plane: np.ndarray, size: int) -> np.ndarray:
    """Bilinear resize of float32 planes [..., S, S] to [..., size, size]: horizontal pass,
    then vertical; ``a[i0] * (1 - f) + a[i1] * f`` in float32."""
    assert plane.dtype == np.float32
    i0, i1, f, g = resize_taps(plane.shape[-1], size)
    h = plane[..., :, i0] * g + plane[..., :, i1] * f
    j0, j1, fy, gy = resize_taps(plane.shape[-2], size)
    return h[..., j0, :] * gy[:, None] + h[..., j1, :] * fy[:, None]


def normalize_u8(x: np.ndarray, scale: np.float32, offset: np.float32) -> np.ndarray:
    return x.astype(np.float32) * scale + offset


def normalize_depth(depth: np.ndarray, diameter_m: float, io: MetricIo = IO) -> np.ndarray:
    """u16 depth codes [K, S, S] -> float32: per render, 0.5 + (q_ref - q) * unit/d clipped to
    [0, 1] on objects (q_ref = median element of the render's nonzero codes), background
    elsewhere."""
    k32 = np.float32(io.depth_unit_m / diameter_m)
    out = np.empty(depth.shape, dtype=np.float32)
    for j in range(depth.shape[0]):
        q = depth[j]
        obj = q > 0
        nz = np.sort(q[obj])
        q_ref = np.int64(nz[nz.size // 2]) if nz.size else np.int64(0)
        v = (q_ref - q.astype(np.int64)).astype(np.float32) * k32
        v = np.clip(v + np.float32(0.5), np.float32(0.0), np.float32(1.0))
        out[j] = np.where(obj, v, io.depth_background)
    return out


def prepare_render(depth: np.ndarray, shade: np.ndarray, diameter_m: float, io: MetricIo = IO) -> np.ndarray:
    """I_r of K samples: depth codes and shading [K, S, S] -> float32 [K, 2, 128, 128]."""
    d = normalize_depth(depth, diameter_m, io)
    s = normalize_u8(shade, io.shade_scale, io.shade_offset)
    return np.stack([resize(d, io.size_px), resize(s, io.size_px)], axis=1)


def prepare_image(gray: np.ndarray, io: MetricIo = IO) -> np.ndarray:
    """I_g: a u8 gray crop [S, S] -> float32 [2, 128, 128] (gray, sharpened gray)."""
    g = normalize_u8(gray, io.gray_scale, io.gray_offset)
    sh = normalize_u8(sharpen(gray, io), io.gray_scale, io.gray_offset)
    return np.stack([resize(g, io.size_px), resize(sh, io.size_px)], axis=0)
