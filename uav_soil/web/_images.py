"""Pictures for the mission view: recent camera captures and the true soil map, as PNG.

Captures are kept by reference (the flight's own arrays, nothing copied in the decision loop)
and encoded only when a page asks, off the event loop.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

__all__ = ["CaptureImages", "png", "soilmap_extent", "soilmap_png"]


def png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise ValueError("PNG encoding failed")
    return bytes(buf.tobytes())


def soilmap_png(mask: np.ndarray, max_px: int = 1000) -> bytes:
    """A soil mask as a transparent PNG: soil brown, the rest clear."""
    m = np.asarray(mask, dtype=np.uint8)
    step = max(1, int(math.ceil(max(m.shape) / max_px)))
    m = m[::step, ::step]
    rgba = np.zeros((*m.shape, 4), np.uint8)
    rgba[m > 0] = (48, 92, 150, 200)  # BGRA of a soil brown
    return png(rgba)


def soilmap_extent(world: Any, url: str = "/api/soilmap.png") -> dict[str, Any]:
    """Where the simulator's map image lies, in mission metres (home at its centre pixel)."""
    cx, cy = world.soil.center_px
    h, w = np.asarray(world.soil.mask).shape[:2]
    r = float(world.res_m)
    return {"url": url, "east_min_m": (-0.5 - cx) * r, "north_max_m": (cy + 0.5) * r,
            "width_m": w * r, "height_m": h * r}


class CaptureImages:
    """The last ``keep`` captures by index, and their PNGs (image or soil mask) once asked."""

    def __init__(self, keep: int = 64) -> None:
        self.keep = keep
        self._images: OrderedDict[int, Any] = OrderedDict()
        self._png: OrderedDict[tuple[int, str], bytes] = OrderedDict()

    def add(self, index: int, image: Any) -> None:
        self._images[index] = image
        while len(self._images) > self.keep:
            self._images.popitem(last=False)

    def cached(self, index: int, kind: str) -> bytes | None:
        return self._png.get((index, kind))

    def encode(self, index: int, kind: str,
               binary: Callable[[np.ndarray], np.ndarray] | None = None) -> bytes | None:
        """The PNG of capture ``index`` (``kind`` "image" or "mask"; thread-safe enough to run
        in a worker: it only reads the array and adds one cache entry)."""
        img = self._images.get(index)
        if img is None:
            return None
        img = np.asarray(img)
        if kind == "mask":
            mask = binary(img) if binary is not None else img >= 128
            data = png(np.asarray(mask, np.uint8) * 255)
        else:
            data = png(img.astype(np.uint8) * 255 if img.dtype == bool else img)
        self.remember(index, kind, data)
        return data

    def remember(self, index: int, kind: str, data: bytes) -> None:
        self._png[(index, kind)] = data
        while len(self._png) > 2 * self.keep:
            self._png.popitem(last=False)
