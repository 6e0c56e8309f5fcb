"""Reader of ``glint metric-data`` files (``*.glmd``, version 1; the layout is documented in
``src/metric/data/format.rs`` and in every file's header ``doc`` field).

Records keep their zlib payloads in memory and are decoded on access, so a file of a few
hundred windows costs its own size in memory, not the ~1 MB per window of decoded planes.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAGIC = b"GLINTMD\n"
FORMAT = "glint-metric-data"
VERSION = 1


@dataclass(frozen=True)
class Window:
    """One decoded record: the camera's gray crop and K rendered samples."""

    meta: dict
    gray: np.ndarray  # uint8 [S, S]
    depth: np.ndarray  # uint16 [K, S, S], 0 = background
    shade: np.ndarray  # uint8 [K, S, S], 0 = background


class MetricData:
    """A ``.glmd`` file: ``header`` (dict), ``meta`` (one dict per record), and the arrays
    ``e_m`` / ``adds_m`` ([N, K] float64, sample 0 = T0) and ``scene_ids`` ([N])."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        buf = self.path.read_bytes()
        if buf[: len(MAGIC)] != MAGIC:
            raise ValueError(f"{self.path}: not a glint metric data file (bad magic)")
        at = len(MAGIC)

        def take(n: int, what: str) -> bytes:
            nonlocal at
            if at + n > len(buf):
                raise ValueError(f"{self.path}: truncated: {what} at byte {at} needs {n} bytes")
            out = buf[at : at + n]
            at += n
            return out

        def u32(what: str) -> int:
            return struct.unpack("<I", take(4, what))[0]

        self.header = json.loads(take(u32("header length"), "header"))
        h = self.header
        if h.get("format") != FORMAT or h.get("version") != VERSION:
            raise ValueError(
                f"{self.path}: {h.get('format')} version {h.get('version')} "
                f"(this reader reads {FORMAT} version {VERSION})"
            )
        self.window_px = int(h["window_px"])
        self.samples = int(h["samples_per_window"])
        self.meta: list[dict] = []
        self._payloads: list[bytes] = []
        while at < len(buf):
            self.meta.append(json.loads(take(u32("record meta length"), "record meta")))
            self._payloads.append(take(u32("record payload length"), "record payload"))
        if len(self.meta) != h["records"]:
            raise ValueError(f"{self.path}: header says {h['records']} records, file has {len(self.meta)}")
        for i, m in enumerate(self.meta):
            if len(m["samples"]) != self.samples:
                raise ValueError(f"{self.path}: record {i} has {len(m['samples'])} samples")
        self.e_m = np.array([[s["e_m"] for s in m["samples"]] for m in self.meta], dtype=np.float64)
        self.adds_m = np.array([[s["adds_m"] for s in m["samples"]] for m in self.meta], dtype=np.float64)
        self.scene_ids = np.array([m["scene_id"] for m in self.meta], dtype=np.int64)
        self.e_m = self.e_m.reshape(len(self.meta), self.samples)
        self.adds_m = self.adds_m.reshape(len(self.meta), self.samples)

    def __len__(self) -> int:
        return len(self.meta)

    @property
    def diameter_m(self) -> float:
        return float(self.header["diameter_m"])

    def window(self, i: int) -> Window:
        """Decodes record ``i`` (undoing the sample-0 differences of samples 1..)."""
        s, k = self.window_px, self.samples
        n = s * s
        raw = zlib.decompress(self._payloads[i])
        if len(raw) != n * (1 + 3 * k):
            raise ValueError(f"{self.path}: record {i} payload has {len(raw)} bytes, expected {n * (1 + 3 * k)}")
        gray = np.frombuffer(raw, dtype=np.uint8, count=n).reshape(s, s)
        planes = np.frombuffer(raw, dtype=np.uint8, offset=n).reshape(k, 3 * n)
        depth = planes[:, : 2 * n].copy().view("<u2").astype(np.uint16).reshape(k, s, s)
        shade = planes[:, 2 * n :].reshape(k, s, s).copy()
        # Samples 1.. are wrapping differences from sample 0 (u16 / u8 modular arithmetic).
        depth[1:] += depth[0]
        shade[1:] += shade[0]
        return Window(meta=self.meta[i], gray=gray.copy(), depth=depth, shade=shade)

    def indices_of_scenes(self, scene_ids) -> np.ndarray:
        """Record indices whose scene is in ``scene_ids``."""
        return np.flatnonzero(np.isin(self.scene_ids, np.asarray(list(scene_ids))))
