"""What the nadir camera sees: a crop of the map, resized to the policy's image.

Image axes: u to the right, v down. With yaw 0 the image top points north, so u is east and v
is south, exactly the map's x and y. A camera yawed by ``yaw_deg`` (clockwise from north) turns
the image with it; :func:`image_to_map_offset` turns an image-space step back into a map step.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = ["image_to_map_offset", "map_to_image_offset", "render_view"]


def render_view(mask: np.ndarray, x_px: float, y_px: float, crop_px: int, *,
                out_px: int = 25, yaw_deg: float = 0.0) -> np.ndarray:
    """Grey view (uint8, ``out_px`` square) of the map square of side ``crop_px`` centred on
    the position; outside the map counts as not soil. Resized with INTER_AREA as the paper."""
    h, w = mask.shape[:2]
    if yaw_deg % 360.0 == 0.0:
        cx, cy = int(round(x_px)), int(round(y_px))
        x0, y0 = cx - crop_px // 2, cy - crop_px // 2
        x1, y1 = x0 + crop_px, y0 + crop_px
        if x0 >= 0 and y0 >= 0 and x1 <= w and y1 <= h:
            crop = mask[y0:y1, x0:x1]
        else:
            crop = np.zeros((crop_px, crop_px), np.uint8)
            sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
            if sx0 < sx1 and sy0 < sy1:
                crop[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = mask[sy0:sy1, sx0:sx1]
    else:
        c = (crop_px - 1) / 2.0
        psi = math.radians(yaw_deg)
        cos_p, sin_p = math.cos(psi), math.sin(psi)
        # dst (u, v) -> src: centre + R(psi) (u - c, v - c)
        m = np.array([[cos_p, -sin_p, x_px - cos_p * c + sin_p * c],
                      [sin_p, cos_p, y_px - sin_p * c - cos_p * c]], np.float64)
        crop = cv2.warpAffine(mask, m, (crop_px, crop_px),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    if crop_px == out_px:
        return np.ascontiguousarray(crop)
    return cv2.resize(crop, (out_px, out_px), interpolation=cv2.INTER_AREA)


def image_to_map_offset(du: float, dv: float, yaw_deg: float) -> tuple[float, float]:
    """An offset in image axes (u right, v down) as a map offset (x east, y south)."""
    psi = math.radians(yaw_deg)
    c, s = math.cos(psi), math.sin(psi)
    return du * c - dv * s, du * s + dv * c


def map_to_image_offset(dx: float, dy: float, yaw_deg: float) -> tuple[float, float]:
    """Inverse of :func:`image_to_map_offset`."""
    psi = math.radians(yaw_deg)
    c, s = math.cos(psi), math.sin(psi)
    return dx * c + dy * s, -dx * s + dy * c
