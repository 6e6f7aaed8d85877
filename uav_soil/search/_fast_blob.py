"""The compiled loop's contour step: the largest external contour of a binary image, its
area and centroid (border following, Suzuki & Abe, in integer arithmetic), equal to
:func:`uav_soil.search.heuristic.largest_blob` (OpenCV's findContours, contourArea and
moments); tests/campaign/test_fast.py checks it on thousands of images. Also home of the
optional numba import the compiled loop shares.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["AVAILABLE", "largest_blob_fast"]

try:  # numba is optional: the plain path gives the same results, only slower.
    import numba

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised when numba is not installed
    numba = None  # type: ignore[assignment]
    AVAILABLE = False

# Clockwise neighbours in image axes (row down): E, SE, S, SW, W, NW, N, NE.
_DR = np.array([0, 1, 1, 1, 0, -1, -1, -1], np.int64)
_DC = np.array([1, 1, 0, -1, -1, -1, 0, 1], np.int64)


def _njit(f: Any) -> Any:
    return numba.njit(cache=True, nogil=True)(f) if AVAILABLE else f


@_njit
def _direction(dr: int, dc: int) -> int:
    for k in range(8):
        if _DR[k] == dr and _DC[k] == dc:
            return k
    return -1


@_njit
def _exterior(pad: np.ndarray, ext: np.ndarray, qr: np.ndarray, qc: np.ndarray) -> None:
    """Mark the background reachable from the frame through 4-connected background."""
    hp, wp = pad.shape
    ext[:, :] = 0
    ext[0, 0] = 1
    qr[0], qc[0] = 0, 0
    n, head = 1, 0
    while head < n:
        r, c = qr[head], qc[head]
        head += 1
        for k in range(0, 8, 2):
            rr, cc = r + _DR[k], c + _DC[k]
            if 0 <= rr < hp and 0 <= cc < wp and pad[rr, cc] == 0 and ext[rr, cc] == 0:
                ext[rr, cc] = 1
                qr[n], qc[n] = rr, cc
                n += 1


@_njit
def _open_ray(pad: np.ndarray, i: int, j: int) -> bool:
    """Whether background (i, j) sees the frame along its row to the left or its column."""
    free = True
    for jj in range(1, j):
        if pad[i, jj] != 0:
            free = False
            break
    if free:
        return True
    free = True
    for ii in range(1, i):
        if pad[ii, j] != 0:
            free = False
            break
    if free:
        return True
    free = True
    for ii in range(i + 1, pad.shape[0] - 1):
        if pad[ii, j] != 0:
            free = False
            break
    return free


@_njit
def _blob(pad: np.ndarray, lab: np.ndarray, ext: np.ndarray, qr: np.ndarray,
          qc: np.ndarray, out: np.ndarray) -> bool:
    """Largest external contour of the 0/1 image inside ``pad`` (a zero frame of one pixel
    around it): out = (area, centroid u, centroid v).

    Same choice as heuristic.largest_blob: contours with area 0 are ignored and the first of
    equal largest areas in OpenCV's order (the last found in raster order) wins.
    """
    hp, wp = pad.shape
    h, w = hp - 2, wp - 2
    lab[:, :] = 0
    have_ext = False
    best_area = 0.0
    found = False
    for i in range(1, h + 1):
        for j in range(1, w + 1):
            if pad[i, j] == 0 or lab[i, j] != 0:
                continue
            # A new 8-connected component; (i, j) is its first pixel in raster order.
            lab[i, j] = 1
            qr[0], qc[0] = i, j
            n, head = 1, 0
            while head < n:
                r, c = qr[head], qc[head]
                head += 1
                for k in range(8):
                    rr, cc = r + _DR[k], c + _DC[k]
                    if pad[rr, cc] != 0 and lab[rr, cc] == 0:
                        lab[rr, cc] = 1
                        qr[n], qc[n] = rr, cc
                        n += 1
            # External unless the background left of its first pixel is enclosed (a blob in
            # another blob's hole). A straight run of background from it to the frame (left,
            # up or down) settles it without the flood fill.
            if not _open_ray(pad, i, j - 1):
                if not have_ext:
                    _exterior(pad, ext, qr, qc)
                    have_ext = True
                if ext[i, j - 1] == 0:
                    continue
            # Border following (Suzuki & Abe) from (i, j), coming from its left neighbour.
            d = 4
            i1 = j1 = -1
            for t in range(8):
                k = (d + t) % 8
                if pad[i + _DR[k], j + _DC[k]] != 0:
                    i1, j1 = i + _DR[k], j + _DC[k]
                    break
            if i1 < 0:
                continue  # a single pixel: area 0
            # Shoelace sums in integers (x = column, y = row), as OpenCV's moments.
            a00 = 0
            a10 = 0
            a01 = 0
            i2, j2 = i1, j1
            i3, j3 = i, j
            px, py = j - 1, i - 1
            x0, y0 = px, py
            while True:
                k0 = _direction(i2 - i3, j2 - j3)
                i4 = j4 = -1
                for t in range(1, 9):
                    k = (k0 - t) % 8
                    rr, cc = i3 + _DR[k], j3 + _DC[k]
                    if pad[rr, cc] != 0:
                        i4, j4 = rr, cc
                        break
                if i4 == i and j4 == j and i3 == i1 and j3 == j1:
                    break
                i2, j2 = i3, j3
                i3, j3 = i4, j4
                nx, ny = j3 - 1, i3 - 1
                dxy = px * ny - nx * py
                a00 += dxy
                a10 += dxy * (px + nx)
                a01 += dxy * (py + ny)
                px, py = nx, ny
            dxy = px * y0 - x0 * py
            a00 += dxy
            a10 += dxy * (px + x0)
            a01 += dxy * (py + y0)
            area = abs(a00) * 0.5
            # ">=": OpenCV lists the contours last-found first, and the first of equal
            # largest areas wins there.
            if area > 0.0 and area >= best_area:
                best_area = area
                if a00 > 0:
                    m00 = a00 * 0.5
                    m10 = a10 * 0.16666666666666666
                    m01 = a01 * 0.16666666666666666
                else:
                    m00 = a00 * -0.5
                    m10 = a10 * -0.16666666666666666
                    m01 = a01 * -0.16666666666666666
                out[0] = area
                out[1] = m10 / m00
                out[2] = m01 / m00
                found = True
    return found


def largest_blob_fast(binary: np.ndarray) -> tuple[float, float, float] | None:
    """(area, u, v) of the largest external contour, or None (for the tests)."""
    if not AVAILABLE:
        raise RuntimeError("numba is not installed")
    h, w = binary.shape
    out = np.zeros(3)
    pad = np.zeros((h + 2, w + 2), np.uint8)
    pad[1:-1, 1:-1] = binary != 0
    n = (h + 2) * (w + 2)
    ok = _blob(pad, np.zeros((h + 2, w + 2), np.int64), np.zeros((h + 2, w + 2), np.uint8),
               np.zeros(n, np.int64), np.zeros(n, np.int64), out)
    return (float(out[0]), float(out[1]), float(out[2])) if ok else None
