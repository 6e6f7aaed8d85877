"""The compiled loop's views: render_view at yaw 0 with OpenCV's INTER_AREA reproduced bit
for bit, and a map's cache of the views its episodes rendered."""

from __future__ import annotations

import numpy as np

from uav_soil.search._jit import njit as _njit

__all__: list[str] = []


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
