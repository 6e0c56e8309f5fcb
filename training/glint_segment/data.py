"""BOP datasets written by ``glint synth`` as training data for the segmenter (issue #17
deliverable 1): prepared inputs, training targets at output resolution, domain randomization.

A dataset root holds split folders (``test/``) of scene folders with ``rgb/``, ``depth/`` (the
LC camera depth, uint16 PNG, ``depth_scale`` mm per unit in ``scene_camera.json``),
``mask_visib/IMG_INST.png`` (one visible mask per GT instance of ``scene_gt.json``) and
``scene_gt_info.json`` (``visib_fract``). Each frame is read and prepared once
(``io.prepare``, the contract's exact preparation) and cached next to the data as
``<root>/.glint_segment_cache_v<N>/<split>_<scene>_<img>.npz``.

Targets (output resolution, 320 x 180; output pixel (x, y) covers the frame pixels that the
decode maps to it, ``floor(u * 320 / W) == x``):

* **instance map**: the majority label of the covered frame pixels (background included;
  ties: background, then the lower instance). Every visible GT pixel counts, however small or
  occluded the instance (``visib_fract`` does not remove pixels from the foreground: a part
  pixel called background would teach the net to miss occluded parts).
* **foreground**: instance map != background.
* **centre**: each instance with at least ``MIN_CENTER_PIXELS`` output pixels has a centre, the
  centre of mass of its full-resolution visible mask mapped to output pixels and rounded; the
  heatmap is ``exp(-r^2 / (2 CENTER_SIGMA_PX^2))`` around it, max over instances (1 exactly at
  the centre pixel: the focal loss's positives). Smaller instances are foreground without a
  centre (the decode's ``min_pixels`` would drop them anyway).
* **offset**: on the pixels of an instance with a centre, (centre - pixel) in output pixels,
  channel 0 = dx, 1 = dy; ``offset_weight`` marks those pixels.

Evaluation also keeps the full-resolution GT instance map and the ignored instances
(``visib_fract`` < ``evaluate.MIN_VISIB``, the BOP targets' 0.1, as ``glint segment-eval``).

Augmentation (``Augment``, seeded; on prepared crops, so the network sees the contract's input
statistics): random crop (even offsets, so input and output crops align; most of them placed
to contain a random part pixel, ``CROP_ON_PARTS_P``), horizontal /
vertical flips (offsets change sign), brightness / per-channel gain / contrast / gamma /
Gaussian noise on the colour, re-colouring of the background (tote colour) keeping its
shading, depth scale and offset jitter, depth noise, extra depth holes (rectangles and pixel
dropout, valid = 0 there).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from .io import IO, SegmentIo, depth_from_png, prepare

#: Cache layout version (bump when the targets or the preparation change).
CACHE_VERSION = 1
#: Standard deviation of the centre heatmap's Gaussian, output pixels (parts are ~12-25
#: output px across, so touching parts' centres stay separate at the decode's NMS radius 3).
CENTER_SIGMA_PX = 2.0
#: Instances with fewer output pixels get no centre (the decode's min_pixels).
MIN_CENTER_PIXELS = IO.min_pixels
#: Visible fraction below which a GT instance is ignored in evaluation (BOP's 0.1).
MIN_VISIB = 0.1
#: Background label of the int16 instance maps.
BACKGROUND = -1


@dataclass
class Frame:
    """One prepared frame: input float16 [5, H_in, W_in]; targets at output resolution."""

    name: str
    x: np.ndarray  # float16 [5, 360, 640]
    part_in: np.ndarray  # bool [360, 640]: input block holds GT part pixels
    inst: np.ndarray  # int16 [180, 320]
    heat: np.ndarray  # float16 [180, 320]
    offset: np.ndarray  # float16 [2, 180, 320]
    offset_weight: np.ndarray  # bool [180, 320]
    gt_full: np.ndarray | None = None  # int16 [H, W] (evaluation)
    ignored: np.ndarray | None = None  # int16 ids of ignored GT instances


def read_png(path: Path) -> np.ndarray:
    return np.array(Image.open(path))


def frames_of(root: Path, split: str = "test"):
    """(scene dir, image id) of every image of a dataset, sorted."""
    out = []
    for scene in sorted(p for p in (Path(root) / split).iterdir() if p.is_dir()):
        cams = json.loads((scene / "scene_camera.json").read_text())
        out += [(scene, int(k)) for k in sorted(cams, key=int)]
    return out


def load_frame_raw(scene: Path, img: int):
    """(rgb u8 [H, W, 3], depth_m f32 [H, W], GT map int16 [H, W], visib_fract [instances])."""
    cam = json.loads((scene / "scene_camera.json").read_text())[str(img)]
    gts = json.loads((scene / "scene_gt.json").read_text())[str(img)]
    infos = json.loads((scene / "scene_gt_info.json").read_text()).get(str(img), [])
    rgb = np.array(Image.open(scene / "rgb" / f"{img:06d}.png").convert("RGB"))
    depth = depth_from_png(read_png(scene / "depth" / f"{img:06d}.png"), float(cam["depth_scale"]))
    gt = np.full(depth.shape, BACKGROUND, dtype=np.int16)
    for i in range(len(gts)):
        path = scene / "mask_visib" / f"{img:06d}_{i:06d}.png"
        if path.exists():
            gt[read_png(path) > 0] = i
    visib = np.array([float(e.get("visib_fract", 1.0)) for e in infos] or [1.0] * len(gts))
    return rgb, depth, gt, visib


def output_targets(gt: np.ndarray, io: SegmentIo = IO):
    """Instance map, heatmap, offsets and offset weight at output resolution (module docs)."""
    h, w = gt.shape
    oh, ow = io.out_height, io.out_width
    v = (np.arange(h) * oh) // h
    u = (np.arange(w) * ow) // w
    cell = (v[:, None] * ow + u[None, :]).ravel()
    n_inst = int(gt.max()) + 1
    counts = np.bincount((gt.ravel().astype(np.int64) + 1) * (oh * ow) + cell, minlength=(n_inst + 1) * oh * ow)
    inst = (counts.reshape(n_inst + 1, oh, ow).argmax(0) - 1).astype(np.int16)
    heat = np.zeros((oh, ow), dtype=np.float32)
    offset = np.zeros((2, oh, ow), dtype=np.float32)
    weight = np.zeros((oh, ow), dtype=bool)
    yy, xx = np.mgrid[0:oh, 0:ow].astype(np.float32)
    for k in range(n_inst):
        mine = inst == k
        if mine.sum() < MIN_CENTER_PIXELS:
            continue
        vs, us = np.nonzero(gt == k)
        cx = round((us.mean() + 0.5) * ow / w - 0.5)
        cy = round((vs.mean() + 0.5) * oh / h - 0.5)
        cx, cy = min(max(cx, 0), ow - 1), min(max(cy, 0), oh - 1)
        heat = np.maximum(heat, np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * CENTER_SIGMA_PX**2)))
        offset[0][mine] = cx - xx[mine]
        offset[1][mine] = cy - yy[mine]
        weight |= mine
    return inst, heat, offset, weight


def part_blocks(gt: np.ndarray, io: SegmentIo = IO) -> np.ndarray:
    """bool [height, width]: the input block (prepare's blocks) contains GT part pixels."""
    from .io import block_edges

    h, w = gt.shape
    ye, xe = block_edges(h, io.height), block_edges(w, io.width)
    part = (gt >= 0).astype(np.int64)
    s = np.add.reduceat(np.add.reduceat(part, ye[:-1], axis=0), xe[:-1], axis=1)
    return s > 0


def build_frame(scene: Path, img: int) -> dict:
    rgb, depth, gt, visib = load_frame_raw(scene, img)
    inst, heat, offset, weight = output_targets(gt)
    return {
        "x": prepare(rgb, depth).astype(np.float16),
        "part_in": part_blocks(gt),
        "inst": inst,
        "heat": heat.astype(np.float16),
        "offset": offset.astype(np.float16),
        "offset_weight": weight,
        "gt_full": gt,
        "ignored": np.nonzero(visib < MIN_VISIB)[0].astype(np.int16),
    }


def load_dataset(root: str | Path, with_gt: bool = False, split: str = "test", progress: bool = True) -> list[Frame]:
    """Every frame of a dataset, prepared (cached under the root)."""
    from tqdm import tqdm

    root = Path(root)
    cache = root / f".glint_segment_cache_v{CACHE_VERSION}"
    cache.mkdir(exist_ok=True)
    out = []
    items = frames_of(root, split)
    for scene, img in tqdm(items, desc=f"frames {root.name}", unit="img", disable=not progress):
        name = f"{split}_{scene.name}_{img:06d}"
        path = cache / f"{name}.npz"
        if not path.exists():
            tmp = cache / f"{name}.tmp.npz"
            np.savez(tmp, **build_frame(scene, img))
            tmp.rename(path)
        z = np.load(path)
        out.append(
            Frame(
                name=f"{root.name}/{name}",
                x=z["x"],
                part_in=z["part_in"],
                inst=z["inst"],
                heat=z["heat"],
                offset=z["offset"],
                offset_weight=z["offset_weight"],
                gt_full=z["gt_full"] if with_gt else None,
                ignored=z["ignored"] if with_gt else None,
            )
        )
    return out


# --- augmentation -----------------------------------------------------------------------

#: Brightness gain range (whole image).
BRIGHTNESS = (0.6, 1.4)
#: Per-channel gain range (white balance).
CHANNEL_GAIN = (0.85, 1.15)
#: Contrast range (around the image mean).
CONTRAST = (0.7, 1.3)
#: Gamma range.
GAMMA = (0.7, 1.4)
#: Colour noise standard deviation range (in [0, 1] units).
COLOUR_NOISE = (0.0, 0.03)
#: Probability of re-colouring the background (the tote) and its gain range.
RECOLOUR_P = 0.5
RECOLOUR_GAIN = (0.5, 1.5)
#: Depth scale range (multiplies the prepared depth: a different camera height / tote size).
DEPTH_SCALE = (0.85, 1.15)
#: Depth offset standard deviation, prepared units (0.1 = 1 cm).
DEPTH_OFFSET_SD = 0.1
#: Depth noise standard deviation range, prepared units.
DEPTH_NOISE = (0.0, 0.02)
#: Extra depth holes: up to this many rectangles of side range (input px), and the pixel
#: dropout fraction range.
HOLES_MAX = 6
HOLE_SIDE = (3, 30)
DROPOUT = (0.0, 0.05)
#: Flip probability, each axis.
FLIP_P = 0.5
#: Probability that a crop is placed to contain a random part pixel (the tote fills about a
#: third of the frame: uniform crops would spend most steps on the floor around it).
CROP_ON_PARTS_P = 0.8


class Augment:
    """Seeded domain randomization of one training sample (module docs)."""

    def __init__(self, seed: int, enabled: bool = True):
        self.rng = np.random.default_rng(seed)
        self.enabled = enabled

    def crop(self, f: Frame, crop_hw: tuple[int, int] | None):
        """(x f32 [5, h, w], part_in, inst, heat, offset, offset_weight) of a random crop."""
        ih, iw = f.x.shape[1:]
        ch, cw = crop_hw if crop_hw else (ih, iw)
        ylo, yhi, xlo, xhi = 0, (ih - ch) // 2, 0, (iw - cw) // 2  # crop origin / 2, inclusive
        if crop_hw and self.rng.random() < CROP_ON_PARTS_P:
            parts = np.flatnonzero(f.part_in)
            if parts.size:
                py, px = divmod(int(parts[self.rng.integers(parts.size)]), iw)
                ylo, yhi = max(ylo, (py - ch + 2) // 2), min(yhi, py // 2)
                xlo, xhi = max(xlo, (px - cw + 2) // 2), min(xhi, px // 2)
        y0 = 2 * int(self.rng.integers(ylo, yhi + 1))
        x0 = 2 * int(self.rng.integers(xlo, xhi + 1))
        oy, ox, oh, ow = y0 // 2, x0 // 2, ch // 2, cw // 2
        x = f.x[:, y0 : y0 + ch, x0 : x0 + cw].astype(np.float32)
        part = f.part_in[y0 : y0 + ch, x0 : x0 + cw]
        t = (
            f.inst[oy : oy + oh, ox : ox + ow],
            f.heat[oy : oy + oh, ox : ox + ow].astype(np.float32),
            f.offset[:, oy : oy + oh, ox : ox + ow].astype(np.float32),
            f.offset_weight[oy : oy + oh, ox : ox + ow],
        )
        return x, part, t

    def __call__(self, f: Frame, crop_hw: tuple[int, int] | None):
        """(x f32 [5, h, w], fg f32 [h/2, w/2], heat, offset [2, ...], offset_weight f32)."""
        x, part, (inst, heat, off, w) = self.crop(f, crop_hw)
        if self.enabled:
            x, part, inst, heat, off, w = self.flip(x, part, inst, heat, off, w)
            x = self.colour(x, part)
            x = self.depth(x)
        fg = (inst >= 0).astype(np.float32)
        return (
            np.ascontiguousarray(x),
            np.ascontiguousarray(fg),
            np.ascontiguousarray(heat),
            np.ascontiguousarray(off),
            np.ascontiguousarray(w.astype(np.float32)),
        )

    def flip(self, x, part, inst, heat, off, w):
        r = self.rng
        if r.random() < FLIP_P:
            x, part, inst, heat, w = x[:, :, ::-1], part[:, ::-1], inst[:, ::-1], heat[:, ::-1], w[:, ::-1]
            off = off[:, :, ::-1] * np.array([-1, 1], dtype=np.float32)[:, None, None]
        if r.random() < FLIP_P:
            x, part, inst, heat, w = x[:, ::-1], part[::-1], inst[::-1], heat[::-1], w[::-1]
            off = off[:, ::-1] * np.array([1, -1], dtype=np.float32)[:, None, None]
        return x, part, inst, heat, off, w

    def colour(self, x, part):
        r = self.rng
        c = x[:3] + 0.5
        if r.random() < RECOLOUR_P:
            gray = c.mean(0)
            col = r.random(3).astype(np.float32)
            col /= max(float(col.max()), 1e-3)
            bg = ~part
            c[:, bg] = gray[bg][None] * col[:, None] * r.uniform(*RECOLOUR_GAIN)
        c = c * r.uniform(*BRIGHTNESS) * r.uniform(*CHANNEL_GAIN, size=3).astype(np.float32)[:, None, None]
        m = c.mean()
        c = (c - m) * r.uniform(*CONTRAST) + m
        c = np.clip(c, 0.0, 1.0) ** r.uniform(*GAMMA)
        c = c + r.normal(0.0, r.uniform(*COLOUR_NOISE), size=c.shape)
        x[:3] = np.clip(c, 0.0, 1.0) - 0.5
        return x

    def depth(self, x):
        r = self.rng
        valid = x[4] > 0
        d = x[3] * r.uniform(*DEPTH_SCALE) + r.normal(0.0, DEPTH_OFFSET_SD)
        d = d + r.normal(0.0, r.uniform(*DEPTH_NOISE), size=d.shape)
        h, w = d.shape
        for _ in range(int(r.integers(0, HOLES_MAX + 1))):
            sh, sw = r.integers(HOLE_SIDE[0], HOLE_SIDE[1] + 1, size=2)
            y0, x0 = int(r.integers(0, max(1, h - sh))), int(r.integers(0, max(1, w - sw)))
            valid[y0 : y0 + sh, x0 : x0 + sw] = False
        valid &= r.random((h, w)) >= r.uniform(*DROPOUT)
        x[3] = np.where(valid, d, 0.0)
        x[4] = valid.astype(np.float32)
        return x
