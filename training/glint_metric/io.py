"""The pinned model contract ``training/metric_io.json`` (also compiled into glint by
``src/metric/io.rs``): input/output names and shapes and the crop preparation constants."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

METRIC_IO_PATH = Path(__file__).resolve().parent.parent / "metric_io.json"
FORMAT = "glint-metric-io"
VERSION = 1


@dataclass(frozen=True)
class MetricIo:
    """The parsed contract (only the fields the training side uses)."""

    raw: dict
    size_px: int
    render_input: str
    image_input: str
    score_output: str
    opset: int
    window_per_m: float
    window_offset_px: float
    sharpen_kernel: np.ndarray  # int32 3x3
    depth_unit_m: float
    depth_background: np.float32
    shade_scale: np.float32
    shade_offset: np.float32
    gray_scale: np.float32
    gray_offset: np.float32

    def window_px(self, diameter_m: float) -> int:
        """S = round(per_m * l_max + offset_px); Rust rounds half away from zero."""
        s = self.window_per_m * diameter_m + self.window_offset_px
        return int(np.floor(s + 0.5))


def load(path: Path = METRIC_IO_PATH) -> MetricIo:
    """Reads and checks the contract."""
    raw = json.loads(Path(path).read_text())
    if raw.get("format") != FORMAT or raw.get("version") != VERSION:
        raise ValueError(f"{path}: not {FORMAT} version {VERSION}")
    model, crop = raw["model"], raw["crop"]
    size = int(crop["size_px"])
    for inp in model["inputs"]:
        if inp["dtype"] != "float32" or inp["shape"][1:] != [2, size, size]:
            raise ValueError(f"{path}: input {inp['name']} is not float32 [batch, 2, {size}, {size}]")
    if crop["resize"]["method"] != "bilinear-half-pixel-separable":
        raise ValueError(f"{path}: unknown resize method {crop['resize']['method']}")
    return MetricIo(
        raw=raw,
        size_px=size,
        render_input=model["inputs"][0]["name"],
        image_input=model["inputs"][1]["name"],
        score_output=model["outputs"][0]["name"],
        opset=int(model["opset"]),
        window_per_m=float(crop["window"]["per_m"]),
        window_offset_px=float(crop["window"]["offset_px"]),
        sharpen_kernel=np.asarray(crop["sharpen"]["kernel"], dtype=np.int32),
        depth_unit_m=float(crop["depth"]["unit_m"]),
        depth_background=np.float32(crop["depth"]["background"]),
        shade_scale=np.float32(crop["shade"]["scale"]),
        shade_offset=np.float32(crop["shade"]["offset"]),
        gray_scale=np.float32(crop["normalize_gray"]["scale"]),
        gray_offset=np.float32(crop["normalize_gray"]["offset"]),
    )


IO = load()
