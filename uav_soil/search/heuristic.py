"""The paper's heuristic: the centroid of the largest soil contour in the binary image.

Spotted means the largest external contour has a non-zero area (the A of Eq. 2); a lone
false-positive pixel has a contour of area 0 and is not a sighting (docs/paper-notes.md,
"The heuristic").
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Sighting", "largest_blob"]


@dataclass(frozen=True, slots=True)
class Sighting:
    """The largest soil blob in an image, in image pixels (u right, v down)."""

    area_px: float
    """Area of the largest external contour (Green's formula, as cv2.contourArea)."""
    centroid_u: float
    """Centroid column of the contour."""
    centroid_v: float
    """Centroid row of the contour."""
    contour: np.ndarray
    """The contour itself, (N, 1, 2) int32, for drawing and for the improved method."""


def largest_blob(binary: np.ndarray) -> Sighting | None:
    """The largest external contour of a binary image and its centroid, or None when nothing
    with a non-zero area is in view."""
    img = binary.astype(np.uint8, copy=False)
    contours, _ = cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    best = None
    best_area = 0.0
    for c in contours:
        if len(c) < 3:
            continue  # a point or a segment encloses nothing
        a = cv2.contourArea(c)
        if a > best_area:
            best, best_area = c, a
    if best is None:
        return None
    m = cv2.moments(best)
    return Sighting(best_area, m["m10"] / m["m00"], m["m01"] / m["m00"], best)
