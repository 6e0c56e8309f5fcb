"""A tiny synthetic BOP dataset in the layout ``glint synth`` writes (rgb/, depth/,
mask_visib/, scene_camera.json, scene_gt.json, scene_gt_info.json), made in Python so the
segmenter's tests depend on no dataset outside the repository: boxes of random colour and
height on a grey floor, some touching, a few depth holes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

W, H = 1280, 720
#: mm per depth unit, as glint synth writes.
DEPTH_SCALE = 0.1
FLOOR_M = 0.8


def make_dataset(root: Path, scenes: int = 1, images: int = 2, parts: int = 5, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    for s in range(scenes):
        d = Path(root) / "test" / f"{s:06d}"
        for sub in ("rgb", "depth", "mask_visib"):
            (d / sub).mkdir(parents=True, exist_ok=True)
        cams, gts, infos = {}, {}, {}
        for img in range(images):
            rgb = np.full((H, W, 3), 90, dtype=np.uint8)
            depth = np.full((H, W), FLOOR_M, dtype=np.float64)
            masks = []
            for k in range(parts):
                w, h = rng.integers(40, 120, size=2)
                x0, y0 = rng.integers(100, W - 200), rng.integers(100, H - 200)
                m = np.zeros((H, W), dtype=bool)
                m[y0 : y0 + h, x0 : x0 + w] = True
                for prev in masks:  # later boxes lie on top
                    prev &= ~m
                masks.append(m)
                rgb[m] = rng.integers(60, 250, size=3)
                depth[m] = FLOOR_M - rng.uniform(0.01, 0.05)
            depth[rng.random((H, W)) < 0.02] = 0.0
            raw = np.round(depth * 1000.0 / DEPTH_SCALE).astype(np.uint16)
            Image.fromarray(rgb).save(d / "rgb" / f"{img:06d}.png")
            Image.fromarray(raw).save(d / "depth" / f"{img:06d}.png")
            gts[str(img)], infos[str(img)] = [], []
            for k, m in enumerate(masks):
                Image.fromarray((m * 255).astype(np.uint8)).save(d / "mask_visib" / f"{img:06d}_{k:06d}.png")
                gts[str(img)].append({"obj_id": 1})
                infos[str(img)].append({"px_count_visib": int(m.sum()), "visib_fract": 1.0 if m.any() else 0.0})
            cams[str(img)] = {"cam_K": [900.0, 0, 640, 0, 900.0, 360, 0, 0, 1], "depth_scale": DEPTH_SCALE}
        (d / "scene_camera.json").write_text(json.dumps(cams))
        (d / "scene_gt.json").write_text(json.dumps(gts))
        (d / "scene_gt_info.json").write_text(json.dumps(infos))
    return Path(root)
