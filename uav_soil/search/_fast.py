"""A compiled episode loop for the search methods (numba, optional).

Bit-identical to :func:`uav_soil.search.episode.run_episode` for the same Generators: the
random draws are the same numbers in the same order (``normal`` then ``random(25, 25)`` per
observation from the observation stream, read off its raw PCG64 outputs with numpy's own
ziggurat and 53-bit rule: a trial's episodes all start from the same state, so the outputs
are drawn once a trial and shared, ``_fast_run.ObservationDraws``; one ``random()`` per
dive/explore decision from the policy stream, drawn ahead in one call, which yields the same
numbers), the view is OpenCV's INTER_AREA reproduced (``_area_resize``), every per-level
constant comes from the same Python functions, and the distance to a waypoint is computed
with Python's ``math.hypot`` (numba's differs in the last bit). What the compiled part
replaces is the Python overhead: the blend and threshold, the found test, the largest
external contour with its area and centroid (border following on the binary image, exact in
integer arithmetic, checked against cv2.findContours/contourArea/moments in the tests) and
the decision rules (naive, heuristic, ours; ours' rare deepest-pixel step is handed back to
the policy's own OpenCV code; seek's rule is its own source compiled, see ``_fast_seek``).

Without numba, :func:`uav_soil.search._fast_run.run_fast` returns None and callers use the
plain path.

Every compiled function that calls another lives in this module: numba's cache checks only
the file of the cached function, so a compiled caller in another module could go on running
a stale callee after an edit. The one exception is seek's loop, ``_fast_seek.seek_episode``,
which calls ``seek.seek_step`` and ``_seek_observe`` here: its cache is stamped with both
files' hashes. The Python driver is in ``_fast_run``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_soil.world.camera import LEVELS

__all__ = ["AVAILABLE", "largest_blob_fast"]

try:  # numba is optional: the plain path gives the same results, only slower.
    import numba

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised when numba is not installed
    numba = None  # type: ignore[assignment]
    AVAILABLE = False

_RUNNING, _DONE, _EXPLORE, _DEEPEST, _REFILL = 0, 1, 2, 3, 4
_ST_RUNNING, _ST_FOUND, _ST_TRUNCATED, _ST_OOB = 0, 1, 2, 3
_STATUS_NAMES = ("running", "found", "truncated", "out_of_bounds")

# Clockwise neighbours in image axes (row down): E, SE, S, SW, W, NW, N, NE.
_DR = np.array([0, 1, 1, 1, 0, -1, -1, -1], np.int64)
_DC = np.array([1, 1, 0, -1, -1, -1, 0, 1], np.int64)


try:  # the ziggurat tables of numpy's standard_normal, as numba ships them for its own
    from numba.np.random._constants import fi_double as _ZIG_F
    from numba.np.random._constants import ki_double as _ZIG_K
    from numba.np.random._constants import wi_double as _ZIG_W
    from numba.np.random._constants import ziggurat_nor_inv_r as _ZIG_INV_R
    from numba.np.random._constants import ziggurat_nor_r as _ZIG_R

    RAW_DRAWS = AVAILABLE
except ImportError:  # pragma: no cover - a numba without them: the plain path
    RAW_DRAWS = False
    _ZIG_F = _ZIG_W = np.zeros(256)
    _ZIG_K = np.zeros(256, np.uint64)
    _ZIG_INV_R = _ZIG_R = 0.0

_TO_DOUBLE = 1.0 / 9007199254740992.0
"""PCG64's next_double: the top 53 bits of a 64-bit output times 2**-53."""
# unsigned constants: a signed one would make numba shift and mask in int64
_U1, _U8, _U11 = np.uint64(1), np.uint64(8), np.uint64(11)
_U255, _U52 = np.uint64(0xFF), np.uint64(0x000FFFFFFFFFFFFF)


def _njit(f: Any) -> Any:
    return numba.njit(cache=True, nogil=True)(f) if AVAILABLE else f


def _njit_inline(f: Any) -> Any:
    """For a helper of the per-step loops: inlined where it is called (numba's IR), not a
    call per step."""
    return numba.njit(cache=True, nogil=True, inline="always")(f) if AVAILABLE else f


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


_N_FS, _N_PRM, _N_LV = 5, 15, LEVELS + 1
_N_IST = 7
_N_FIXED = _N_FS + _N_PRM + 4 * _N_LV + 3  # fs, prm, four level tables, blob


@_njit
def _float_parts(fl: np.ndarray) -> tuple[np.ndarray, ...]:
    a = _N_FS
    b = a + _N_PRM
    c = b + _N_LV
    d = c + _N_LV
    e = d + _N_LV
    f = e + _N_LV
    return fl[:a], fl[a:b], fl[b:c], fl[c:d], fl[d:e], fl[e:f], fl[f:f + 3]


@_njit
def _int_parts(it: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The integer state and the two flood-fill queues (the labels are ``work[2]``)."""
    n = side * side
    return it[:_N_IST], it[_N_IST:_N_IST + n], it[_N_IST + n:_N_IST + 2 * n]


@_njit
def _apply(fs: np.ndarray, ist: np.ndarray, side: np.ndarray, xmax: float, ymax: float,
           dx: float, dy: float, dlevel: int) -> int:
    """Episode.step: count the action, stop out of bounds, else move and add the distance."""
    ist[2] += 1
    nx, ny = fs[0] + dx, fs[1] + dy
    if not (0.0 <= nx <= xmax and 0.0 <= ny <= ymax):
        ist[3] = _ST_OOB
        return _DONE
    level = ist[0]
    new_level = min(LEVELS, max(0, level + dlevel))
    dz = side[new_level] - side[level]
    fs[2] += math.sqrt(dx * dx + dy * dy + dz * dz)
    fs[0], fs[1] = nx, ny
    ist[0] = new_level
    return _RUNNING


@_njit
def _observe_end(view: np.ndarray, alpha: float, uni: np.ndarray, first: bool,
                 prm: np.ndarray, ist: np.ndarray, pad: np.ndarray) -> bool:
    """Threshold the new view into ``pad`` and test found/truncated (not on the first)."""
    h, w = view.shape
    threshold, frac = prm[0], prm[1]
    # np.rint(v) >= t without a ufunc call per pixel: v > t - 0.5, or exactly t - 0.5 when
    # rounding half to even goes up (t even). t - 0.5 is exact in binary.
    half_below = threshold - 0.5
    tie_up = int(threshold) % 2 == 0
    keep = 1.0 - alpha
    bump = 255.0 * alpha
    count = 0
    for r in range(h):
        for c in range(w):
            v = view[r, c] * keep
            if uni[r, c] < frac:
                v = v + bump
            on = v > half_below or (v == half_below and tie_up)
            pad[r + 1, c + 1] = 1 if on else 0
            count += 1 if on else 0
    level = ist[0]
    if not first:
        if level <= prm[3] and count >= prm[2]:
            ist[3] = _ST_FOUND
            return True
        if ist[2] >= prm[4]:
            ist[3] = _ST_TRUNCATED
            return True
    return False


@_njit
def _observe_decide(view: np.ndarray, alpha: float, uni: np.ndarray, first: bool,
                    fl: np.ndarray, it: np.ndarray, wps: np.ndarray, pol: np.ndarray,
                    work: np.ndarray) -> int:
    """Threshold the new view, test found/truncated, decide and apply the next action.

    Returns _DONE, _RUNNING (render the next view), _EXPLORE (the caller computes the
    waypoint distance with math.hypot and calls _explore) or _DEEPEST (the caller finds the
    blob's deepest pixel and calls _toward). The state is packed into few
    arrays because numba's call overhead grows with the number of arguments.
    """
    fs, prm, side, gamma, fprob, _, blob = _float_parts(fl)
    ist, qr, qc = _int_parts(it, work.shape[1])
    pad, ext, lab = work[0], work[1], work[2]
    if _observe_end(view, alpha, uni, first, prm, ist, pad):
        return _DONE
    level = ist[0]
    down = -1 if level > 0 else 0
    up = 1 if level < LEVELS else 0
    n_wp = wps.shape[0]
    if prm[5] == 0:  # naive: next waypoint at the lowest height
        i = ist[1] % n_wp
        ist[1] += 1
        return _apply(fs, ist, side, prm[6], prm[7], wps[i, 0] - fs[0], wps[i, 1] - fs[1],
                      down)
    has = _blob(pad, lab, ext, qr, qc, blob)
    if prm[5] == 2:
        return _ours(has, fl, ist, pad, wps, pol)
    if has:
        g = gamma[level]
        du = g * (blob[1] - prm[8])
        dv = g * (blob[2] - prm[8])
        # image_to_map_offset at yaw 0: cos = 1, sin = 0, the same float operations.
        dx = du * 1.0 - dv * 0.0
        dy = du * 0.0 + dv * 1.0
        return _apply(fs, ist, side, prm[6], prm[7], dx, dy, down if prm[9] == 1 else up)
    hit = pol[ist[4]] < fprob[level]
    ist[4] += 1
    dive = hit if prm[10] == 1 else not hit
    if dive:
        return _apply(fs, ist, side, prm[6], prm[7], 0.0, 0.0, down)
    i = ist[1] % n_wp
    fs[3] = wps[i, 0] - fs[0]
    fs[4] = wps[i, 1] - fs[1]
    return _EXPLORE


@_njit
def _to_explore(fs: np.ndarray, ist: np.ndarray, wps: np.ndarray) -> int:
    i = ist[1] % wps.shape[0]
    fs[3] = wps[i, 0] - fs[0]
    fs[4] = wps[i, 1] - fs[1]
    return _EXPLORE


@_njit
def _toward(u: float, v: float, fl: np.ndarray, ist: np.ndarray) -> int:
    """SearchPolicy._toward_centroid: gamma * (point - image centre), one level down/up."""
    fs, prm, side, gamma, _, _, _ = _float_parts(fl)
    level = ist[0]
    g = gamma[level]
    du = g * (u - prm[8])
    dv = g * (v - prm[8])
    dx = du * 1.0 - dv * 0.0
    dy = du * 0.0 + dv * 1.0
    down = -1 if level > 0 else 0
    up = 1 if level < LEVELS else 0
    return _apply(fs, ist, side, prm[6], prm[7], dx, dy, down if prm[9] == 1 else up)


@_njit
def _ours(has: bool, fl: np.ndarray, ist: np.ndarray, pad: np.ndarray, wps: np.ndarray,
          pol: np.ndarray) -> int:
    """SearchPolicy._ours: exhausted blobs, stall detection, deepest point (via Python)."""
    fs, prm, side, gamma, fprob, _, blob = _float_parts(fl)
    n_stall = int(prm[12])
    n_exh = int(prm[4]) + 1
    mem = fl[_N_FIXED:]
    rx, ry = mem[:n_stall], mem[n_stall:2 * n_stall]
    exx = mem[2 * n_stall:2 * n_stall + n_exh]
    exy = mem[2 * n_stall + n_exh:2 * n_stall + 2 * n_exh]
    level = ist[0]
    if has:
        g = gamma[level]
        du = g * (blob[1] - prm[8])
        dv = g * (blob[2] - prm[8])
        cx = fs[0] + (du * 1.0 - dv * 0.0)
        cy = fs[1] + (du * 0.0 + dv * 1.0)
        for k in range(ist[6]):
            ax, ay = cx - exx[k], cy - exy[k]
            if ax * ax + ay * ay <= prm[14]:
                ist[5] = 0
                return _to_explore(fs, ist, wps)
        if level == 0:
            n = ist[5]
            if n == n_stall:  # keep the last n_stall positions, oldest first
                for k in range(n_stall - 1):
                    rx[k], ry[k] = rx[k + 1], ry[k + 1]
                n -= 1
            rx[n], ry[n] = fs[0], fs[1]
            ist[5] = n + 1
            if ist[5] == n_stall:
                mx = 0.0
                my = 0.0
                for k in range(n_stall):
                    mx += rx[k]
                for k in range(n_stall):
                    my += ry[k]
                mx = mx / n_stall
                my = my / n_stall
                stalled = True
                for k in range(n_stall):
                    ax, ay = rx[k] - mx, ry[k] - my
                    if not ax * ax + ay * ay <= prm[13]:
                        stalled = False
                        break
                if stalled:
                    e = ist[6]
                    exx[e], exy[e] = mx, my
                    ist[6] = e + 1
                    ist[5] = 0
                    return _to_explore(fs, ist, wps)
        else:
            ist[5] = 0
        col, row = int(np.rint(blob[1])), int(np.rint(blob[2]))
        if not (0 <= row < pad.shape[0] - 2 and 0 <= col < pad.shape[1] - 2
                and pad[row + 1, col + 1] != 0):
            return _DEEPEST  # a C-shaped blob: the caller finds its deepest pixel
        return _toward(blob[1], blob[2], fl, ist)
    ist[5] = 0
    if level == 0:
        return _to_explore(fs, ist, wps)  # a dive cannot go lower
    hit = pol[ist[4]] < fprob[level]
    ist[4] += 1
    dive = hit if prm[10] == 1 else not hit
    if dive:
        return _apply(fs, ist, side, prm[6], prm[7], 0.0, 0.0, -1)
    return _to_explore(fs, ist, wps)


@_njit
def _explore(dist: float, fl: np.ndarray, it: np.ndarray) -> int:
    """SearchPolicy._explore: at most one footprint toward the waypoint, climbing a level."""
    fs, prm, side, _, _, _, _ = _float_parts(fl)
    ist = it[:_N_IST]
    dx, dy = fs[3], fs[4]
    level = ist[0]
    reach = side[level]
    if dist <= reach:
        ist[1] += 1
    else:
        dx, dy = dx * reach / dist, dy * reach / dist
    return _apply(fs, ist, side, prm[6], prm[7], dx, dy, 1 if level < LEVELS else 0)


@_njit
def _exact_product(x: float, y: float) -> tuple[float, float]:
    """x * y as hi + lo exactly (Dekker's split; no FMA, which numba does not promise)."""
    z = x * y
    c = 134217729.0 * x
    xh = c - (c - x)
    xl = x - xh
    c = 134217729.0 * y
    yh = c - (c - y)
    yl = y - yh
    return z, ((xh * yh - z) + xh * yl + xl * yh) + xl * yl


@_njit
def _hypot(a: float, b: float) -> float:
    """Python's math.hypot for two finite values, bit for bit (numba's, libm's, differs in
    the last bit for ~0.5 % of inputs): scale to [0.5, 1), sum the exact squares with
    compensation, take the root and correct it once by the residual."""
    a, b = abs(a), abs(b)
    mx = a if a > b else b
    if mx == 0.0:
        return mx
    _, e = math.frexp(mx)
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for x in (a * scale, b * scale):
        hi, lo = _exact_product(x, x)
        s = csum + hi
        frac2 += hi - (s - csum)
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _exact_product(-h, h)
    s = csum + hi
    frac2 += hi - (s - csum)
    csum = s
    frac1 += lo
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


@_njit
def _area_resize(src: np.ndarray, x0: int, y0: int, mode: int, di: np.ndarray,
                 si: np.ndarray, al: np.ndarray, out: np.ndarray, buf: np.ndarray,
                 acc: np.ndarray) -> None:
    """cv2.resize(src[y0:, x0:] square, out.shape, INTER_AREA) for uint8, bit for bit.

    ``mode`` 1: the crop is the output's size (a copy). ``mode`` f > 1: OpenCV's integer
    scale path (f x f block sums; f = 2 rounds half up as its vector code does, other f
    through its float scale). ``mode`` -1: the general path, with the weight table of
    ``area_table`` (di: output index, si: source index, al: float32 weight), summed in
    float32 in OpenCV's order. A zero pixel adds exactly nothing, so it is skipped, and a
    source row's horizontal pass is reused when the table lists it twice in a row.
    """
    n = out.shape[0]
    if mode == 1:
        for r in range(n):
            for c in range(n):
                out[r, c] = src[y0 + r, x0 + c]
        return
    if mode > 1:
        f = mode
        area = f * f
        inv = np.float32(1.0) / np.float32(area)
        for r in range(n):
            for c in range(n):
                s = 0
                for rr in range(y0 + r * f, y0 + r * f + f):
                    for cc in range(x0 + c * f, x0 + c * f + f):
                        s += src[rr, cc]
                if f == 2:
                    out[r, c] = (s + 2) >> 2
                else:
                    v = np.rint(np.float32(s) * inv)
                    out[r, c] = 255 if v > 255.0 else np.uint8(v)
        return
    nt = di.shape[0]
    for d in range(n):
        acc[d] = np.float32(0.0)
    prev = di[0]
    last_row = -1
    for j in range(nt):
        beta = al[j]
        dy = di[j]
        row = y0 + si[j]
        if row != last_row:
            last_row = row
            for d in range(n):
                buf[d] = np.float32(0.0)
            for t in range(nt):
                p = src[row, x0 + si[t]]
                if p != 0:
                    buf[di[t]] += np.float32(p) * al[t]
        if dy != prev:
            for d in range(n):
                v = np.rint(acc[d])
                out[prev, d] = 255 if v > 255.0 else (0 if v < 0.0 else np.uint8(v))
                acc[d] = beta * buf[d]
            prev = dy
        else:
            for d in range(n):
                acc[d] += beta * buf[d]
    for d in range(n):
        v = np.rint(acc[d])
        out[prev, d] = 255 if v > 255.0 else (0 if v < 0.0 else np.uint8(v))


@_njit
def _view(mask: np.ndarray, x: float, y: float, k: int, mode: int, di: np.ndarray,
          si: np.ndarray, al: np.ndarray, crop: np.ndarray, out: np.ndarray,
          buf: np.ndarray, acc: np.ndarray) -> None:
    """render_view at yaw 0: the k x k crop centred on the rounded position (outside the
    map is not soil), resized to ``out`` with INTER_AREA."""
    h, w = mask.shape
    x0 = int(np.rint(x)) - k // 2
    y0 = int(np.rint(y)) - k // 2
    if x0 >= 0 and y0 >= 0 and x0 + k <= w and y0 + k <= h:
        _area_resize(mask, x0, y0, mode, di, si, al, out, buf, acc)
        return
    for r in range(k):
        for c in range(k):
            yy, xx = y0 + r, x0 + c
            crop[r, c] = mask[yy, xx] if 0 <= yy < h and 0 <= xx < w else 0
    _area_resize(crop, 0, 0, mode, di, si, al, out, buf, acc)


@_njit
def _cached_view(mask: np.ndarray, x: float, y: float, level: int, crop_k: np.ndarray,
                 modes: np.ndarray, tab_i: np.ndarray, tab_a: np.ndarray,
                 tab_lo: np.ndarray, cache_keys: np.ndarray, cache_slot: np.ndarray,
                 store: np.ndarray, fill: np.ndarray, crop: np.ndarray,
                 buf: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """The view at (x, y, level), from this map's cache when an episode saw it before.

    The cache is an open-addressing table keyed by (crop side, x0, y0), as the Python
    driver's dict was; ``store`` holds the views (its last slot is scratch, never cached),
    ``fill[0]`` counts them, and a full store simply stops caching.
    """
    k = crop_k[level]
    x0 = int(np.rint(x)) - k // 2
    y0 = int(np.rint(y)) - k // 2
    # A key per (k, x0, y0) for any map size: |x0|, |y0| < kmax off the map at most (the
    # position itself is on it), so each part has its own range.
    kmax = crop_k.max()
    h, w = mask.shape
    key = (k * (w + 2 * kmax) + (x0 + kmax)) * (h + 2 * kmax) + (y0 + kmax)
    size = cache_keys.shape[0]
    slot = (key * 0x9E3779B1) & (size - 1)
    while cache_keys[slot] != -1:
        if cache_keys[slot] == key:
            return store[cache_slot[slot]]
        slot = (slot + 1) & (size - 1)
    n = fill[0]
    if n < store.shape[0] - 1 and 2 * (n + 1) <= size:
        out = store[n]
        fill[0] = n + 1
        cache_keys[slot] = key
        cache_slot[slot] = n
    else:
        out = store[store.shape[0] - 1]
    lo, hi = tab_lo[level], tab_lo[level + 1]
    _view(mask, x, y, k, modes[level], tab_i[0, lo:hi], tab_i[1, lo:hi], tab_a[lo:hi],
          crop, out, buf, acc)
    return out


@_njit
def _standard_normal(raw: np.ndarray, cur: np.ndarray) -> float:
    """numpy's Generator.standard_normal (its ziggurat, as numba implements it) from the
    raw 64-bit outputs ``raw[cur[0]:]``, advancing ``cur[0]``; NaN, with ``cur[0]``
    untouched, when ``raw`` runs out first."""
    i = cur[0]
    n = raw.size
    while True:
        if i >= n:
            return math.nan
        r = raw[i]
        i += 1
        idx = r & _U255
        r >>= _U8
        sign = r & _U1
        rabs = (r >> _U1) & _U52
        x = rabs * _ZIG_W[idx]
        if sign != 0:
            x = -x
        if rabs < _ZIG_K[idx]:
            cur[0] = i
            return x
        if idx == 0:
            while True:
                if i + 2 > n:
                    return math.nan
                xx = -_ZIG_INV_R * np.log1p(-((raw[i] >> _U11) * _TO_DOUBLE))
                yy = -np.log1p(-((raw[i + 1] >> _U11) * _TO_DOUBLE))
                i += 2
                if yy + yy > xx * xx:
                    cur[0] = i
                    if (rabs >> _U8) & _U1:
                        return -(_ZIG_R + xx)
                    return _ZIG_R + xx
        else:
            if i >= n:
                return math.nan
            u = (raw[i] >> _U11) * _TO_DOUBLE
            i += 1
            if (_ZIG_F[idx - _U1] - _ZIG_F[idx]) * u + _ZIG_F[idx] < np.exp(-0.5 * x * x):
                cur[0] = i
                return x


@_njit_inline
def _draw_observation(raw: np.ndarray, cur: np.ndarray, uni: np.ndarray, nu_sd: float,
                      base: float) -> float:
    """An observation's draws as VisibilityModel.observe makes them, from the raw outputs
    ``raw`` at ``cur[0]``: returns its noise weight (``base`` + normal(0, nu_sd), clipped
    to [0, 1]) and fills ``uni`` with its uniforms (``random((n, n))``); counts it in
    ``cur[1]``. NaN, with ``cur`` untouched, when ``raw`` runs out first."""
    n = uni.shape[0]
    nn = n * n
    start = cur[0]
    z = _standard_normal(raw, cur)
    if math.isnan(z) or cur[0] + nn > raw.size:
        cur[0] = start
        return math.nan
    alpha = base + (0.0 + nu_sd * z)
    alpha = min(1.0, max(0.0, alpha))
    o = cur[0]
    for r in range(n):
        for c in range(n):
            uni[r, c] = (raw[o + r * n + c] >> _U11) * _TO_DOUBLE
    cur[0] = o + nn
    cur[1] += 1
    return alpha


@_njit
def _episode(mask: np.ndarray, fl: np.ndarray, it: np.ndarray, work: np.ndarray,
             wps: np.ndarray, pol: np.ndarray, raw: np.ndarray, cur: np.ndarray,
             uni: np.ndarray, nu_sd: float,
             base_alpha: np.ndarray, crop_k: np.ndarray, modes: np.ndarray,
             tab_i: np.ndarray, tab_a: np.ndarray, tab_lo: np.ndarray,
             cache_keys: np.ndarray, cache_slot: np.ndarray, store: np.ndarray,
             fill: np.ndarray, crop: np.ndarray, buf: np.ndarray, acc: np.ndarray) -> int:
    """The whole episode loop (naive, heuristic, ours) until it ends (_DONE), needs the
    deepest pixel of a C-shaped blob (_DEEPEST: the caller steps and calls again) or more
    draws (_REFILL: the caller extends ``raw`` and calls again; the step is redone).

    Per step, as run_episode: the view, then the observation's draws from the observation
    stream's raw 64-bit outputs ``raw`` at ``cur[0]`` (what its Generator would give:
    ``normal(0, nu_sd)``, then ``random((n, n))``); then threshold, decide and move.
    ``cur[1]`` counts the observations made (the first one is the start's), ``cur[2]`` the
    waypoints asked of the pattern by a heuristic or ours (every _EXPLORE; a naive method
    reads one every step).
    """
    while True:
        level = it[0]
        view = _cached_view(mask, fl[0], fl[1], level, crop_k, modes, tab_i, tab_a, tab_lo,
                            cache_keys, cache_slot, store, fill, crop, buf, acc)
        alpha = _draw_observation(raw, cur, uni, nu_sd, base_alpha[level])
        if math.isnan(alpha):
            return _REFILL
        code = _observe_decide(view, alpha, uni, cur[1] == 1, fl, it, wps, pol, work)
        if code == _EXPLORE:
            cur[2] += 1
            code = _explore(_hypot(fl[3], fl[4]), fl, it)
        if code != _RUNNING:  # _DONE, or _DEEPEST for the caller
            return code


@_njit
def _seek_observe(mask: np.ndarray, fl: np.ndarray, it: np.ndarray, work: np.ndarray,
                  raw: np.ndarray, cur: np.ndarray, uni: np.ndarray, nu_sd: float,
                  base_alpha: np.ndarray, crop_k: np.ndarray, modes: np.ndarray,
                  tab_i: np.ndarray, tab_a: np.ndarray, tab_lo: np.ndarray,
                  cache_keys: np.ndarray, cache_slot: np.ndarray, store: np.ndarray,
                  fill: np.ndarray, crop: np.ndarray, buf: np.ndarray, acc: np.ndarray,
                  act: np.ndarray) -> int:
    """seek's half of a step, in one compiled call (its decision, ``seek.seek_step``, is
    compiled in its own module and called from Python between two of these).

    First the pending decision: when ``act[0]`` is set, Episode.step's move by ``act[1:4]``
    (dx, dy, dlevel), which may end the episode out of bounds. Then, still running, the
    observation as ``_episode`` makes it (the view, its draws from ``raw`` at ``cur[0]``,
    the threshold into ``work[0]``) and the found and truncated tests. Returns _DONE,
    _RUNNING (seek decides on ``work[0]``) or _REFILL (extend ``raw`` and call again: the
    move is not made twice)."""
    fs, prm, side, _, _, _, _ = _float_parts(fl)
    ist = it[:_N_IST]
    if act[0] != 0.0:
        act[0] = 0.0
        if _apply(fs, ist, side, prm[6], prm[7], act[1], act[2], int(act[3])) == _DONE:
            return _DONE
    level = ist[0]
    view = _cached_view(mask, fs[0], fs[1], level, crop_k, modes, tab_i, tab_a, tab_lo,
                        cache_keys, cache_slot, store, fill, crop, buf, acc)
    alpha = _draw_observation(raw, cur, uni, nu_sd, base_alpha[level])
    if math.isnan(alpha):
        return _REFILL
    if _observe_end(view, alpha, uni, cur[1] == 1, prm, ist, work[0]):
        return _DONE
    return _RUNNING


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
