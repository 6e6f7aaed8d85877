"""A GeoTIFF orthophoto made for the tests: a UTM (EPSG:326NN) image around a point, textured
like a field, with a square of one known colour at a known lat/lon (written with tifffile and
its GeoTIFF tags, as OpenDroneMap writes them: ModelPixelScale, ModelTiepoint, GeoKeys)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

MARK_RGB = (255, 0, 255)
"""The marker's colour."""


def utm_epsg(lat_deg: float, lon_deg: float) -> int:
    zone = int((lon_deg + 180.0) // 6.0) + 1
    return (32600 if lat_deg >= 0 else 32700) + zone


def write_orthophoto(path: Path, *, center: tuple[float, float], size_m: float,
                     mark: tuple[float, float], mark_m: float = 8.0, res_m: float = 0.5,
                     rng: np.random.Generator) -> int:
    """Write a ``size_m`` square GeoTIFF centred at ``center`` (lat, lon) with a ``mark_m``
    square of :data:`MARK_RGB` centred at ``mark`` (lat, lon); returns its EPSG code."""
    import tifffile
    from pyproj import Transformer

    epsg = utm_epsg(*center)
    tr = Transformer.from_crs(4326, epsg, always_xy=True)
    cx, cy = tr.transform(center[1], center[0])
    n = int(round(size_m / res_m))
    x0, y0 = cx - size_m / 2, cy + size_m / 2
    # a field-like texture: green and brown patches (smoothed noise), faint drill rows
    import cv2

    base = cv2.GaussianBlur(rng.normal(0.0, 1.0, (n, n)).astype(np.float32), (0, 0), 18.0)
    base = (base - base.min()) / max(1e-9, float(np.ptp(base)))
    rows = 0.06 * (np.arange(n) % 6 < 3)[None, :]
    img = np.empty((n, n, 3), np.uint8)
    img[..., 0] = np.clip(80 + 70 * base + 40 * rows, 0, 255).astype(np.uint8)
    img[..., 1] = np.clip(120 + 20 * (1 - base) + 40 * rows, 0, 255).astype(np.uint8)
    img[..., 2] = np.clip(50 + 25 * base, 0, 255).astype(np.uint8)
    mx, my = tr.transform(mark[1], mark[0])
    col, row = (mx - x0) / res_m, (y0 - my) / res_m
    half = mark_m / res_m / 2
    img[int(row - half):int(row + half), int(col - half):int(col + half)] = MARK_RGB
    tifffile.imwrite(path, img, photometric="rgb", extratags=[
        (33550, 12, 3, (res_m, res_m, 0.0), True),
        (33922, 12, 6, (0.0, 0.0, 0.0, x0, y0, 0.0), True),
        # GTModelType projected, GTRasterType PixelIsArea, ProjectedCSType EPSG
        (34735, 3, 16, (1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, epsg), True)])
    return epsg
