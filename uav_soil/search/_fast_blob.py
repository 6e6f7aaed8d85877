"""The compiled loop's blob analysis: the largest external contour of a binary image, its
area and centroid, by border following in integer arithmetic (what cv2.findContours,
contourArea and moments give; checked against them in tests/campaign/test_fast.py)."""

from __future__ import annotations

import numpy as np

from uav_soil.search._jit import AVAILABLE
from uav_soil.search._jit import njit as _njit

__all__ = ["largest_blob_fast"]

# Clockwise neighbours in image axes (row down): E, SE, S, SW, W, NW, N, NE.
_DR = np.array([0, 1, 1, 1, 0, -1, -1, -1], np.int64)
_DC = np.array([1, 1, 0, -1, -1, -1, 0, 1], np.int64)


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
    equal largest areas in OpenCV's order (the last found in raster order) wins. The planes
    are walked as flat arrays (a neighbour is an offset; the frame keeps every offset
    inside), and the border follower carries its position and heading instead of
    recovering them.
    """
    hp, wp = pad.shape
    h, w = hp - 2, wp - 2
    flat = pad.reshape(hp * wp)
    seen = lab.reshape(hp * wp)
    seen[:] = 0
    # E, SE, S, SW, W, NW, N, NE as flat offsets (the order of _DR, _DC)
    offs = (1, wp + 1, wp, wp - 1, -1, -wp - 1, -wp, -wp + 1)
    have_ext = False
    best_area = 0.0
    found = False
    for i in range(1, h + 1):
        row = i * wp
        for j in range(1, w + 1):
            p = row + j
            if flat[p] == 0 or seen[p] != 0:
                continue
            # A new 8-connected component; p is its first pixel in raster order. Span
            # fill: mark a pixel's whole run (1), then queue one pixel of every run touching
            # it in the rows above and below, diagonals included. A queued pixel is marked
            # 2, so no pixel is queued twice and the queue never outgrows the image.
            seen[p] = 2
            qr[0] = p
            n = 1
            while n > 0:
                n -= 1
                q = qr[n]
                if seen[q] == 1:
                    continue
                lo = q
                while flat[lo - 1] != 0:
                    lo -= 1
                hi = q
                while flat[hi + 1] != 0:
                    hi += 1
                for x in range(lo, hi + 1):
                    seen[x] = 1
                for d in (-wp, wp):
                    in_run = False
                    for x in range(lo - 1 + d, hi + 2 + d):
                        if flat[x] == 0 or seen[x] == 1:
                            in_run = False
                        elif not in_run:
                            in_run = True
                            if seen[x] == 0:
                                seen[x] = 2
                                qr[n] = x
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
            # Border following (Suzuki & Abe) from p, coming from its left neighbour.
            k1 = -1
            for t in range(8):
                k = (4 + t) % 8
                if flat[p + offs[k]] != 0:
                    k1 = k
                    break
            if k1 < 0:
                continue  # a single pixel: area 0
            p1 = p + offs[k1]
            # Shoelace sums in integers (x = column, y = row), as OpenCV's moments.
            a00 = 0
            a10 = 0
            a01 = 0
            p3 = p
            r3, c3 = i, j
            back = k1  # heading from p3 back to the previous border pixel
            px, py = j - 1, i - 1
            x0, y0 = px, py
            while True:
                k4 = -1
                for t in range(1, 9):
                    k = (back - t) % 8
                    if flat[p3 + offs[k]] != 0:
                        k4 = k
                        break
                p4 = p3 + offs[k4]
                if p4 == p and p3 == p1:
                    break
                p3 = p4
                r3 += _DR[k4]
                c3 += _DC[k4]
                back = (k4 + 4) % 8
                nx, ny = c3 - 1, r3 - 1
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
    ok = _blob(pad, np.zeros((h + 2, w + 2), np.uint8), np.zeros((h + 2, w + 2), np.uint8),
               np.zeros(n, np.int64), np.zeros(n, np.int64), out)
    return (float(out[0]), float(out[1]), float(out[2])) if ok else None
