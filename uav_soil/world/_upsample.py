"""The fast map generator's last stage, compiled: a bicubic upsample by an integer factor
fused with the threshold, and the threshold's quantile.

:class:`CubicThreshold` computes exactly what ``cv2.compare(cv2.resize(low, ...,
INTER_CUBIC), level, CMP_GT)`` computes on OpenCV's own (generic) code path: the same
per-column float32 coefficients (A = -0.75), the same clamped taps, the horizontal pass
summed left to right and the vertical pass summed as OpenCV's vector loop sums it (the last
tap first; its scalar tail past a row's last whole vector sums the other way, and the
paper's 1000 px rows have none). ``tests/science/test_upsample.py`` checks it bit for bit
against OpenCV with its Intel IPP path turned off. (With IPP on, as the wheels ship it,
OpenCV takes IPP's own cubic, which differs in the last bits on about half the pixels: about
0.5 mask pixels a map.)
It never stores the upsampled float image: the vertical pass writes the mask directly, and
rows and columns past the map are skipped. At 200 -> 1000 px it takes about 0.43 ms where
OpenCV's resize and compare take about 0.7 ms.

:func:`quantile32` is ``np.quantile``'s default (linear) method on a finite float32 array,
to the bit, from one selection instead of numpy's four.

The compiled pass is used where numba is loaded anyway and the pass is already in numba's
cache, or where many maps are drawn (the campaign and the Gymnasium env call
:func:`prefer_compiled`, and compile it once); elsewhere, and without numba, the upsample
runs numpy code with the same arithmetic (about 16 ms a map). A flight draws one map:
importing numba and compiling the pass would cost it far more (about a second, once).
"""

from __future__ import annotations

import importlib.util
import math
import sys
from typing import Any

import numpy as np

__all__ = ["AVAILABLE", "CubicThreshold", "compiled_passes", "prefer_compiled",
           "quantile32"]

AVAILABLE = importlib.util.find_spec("numba") is not None
"""Whether numba is installed (it is imported only by :func:`compiled_passes`)."""

_A = np.float32(-0.75)
"""OpenCV's bicubic parameter."""


def _coefficients(src: int, dst: int) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's taps and weights for a resize of ``src`` to ``dst`` samples: (4, dst) clamped
    source indices and (4, dst) float32 weights, computed in OpenCV's float32 steps."""
    f32, one = np.float32, np.float32(1.0)
    scale = src / dst
    idx = np.empty((4, dst), np.int64)
    w = np.empty((4, dst), np.float32)
    for d in range(dst):
        fx = f32((d + 0.5) * scale - 0.5)  # double, then float, as cv::resize
        sx = math.floor(fx)
        x = f32(fx - f32(sx))
        c0 = ((_A * (x + one) - f32(5.0) * _A) * (x + one) + f32(8.0) * _A) * (x + one) \
            - f32(4.0) * _A
        c1 = ((_A + f32(2.0)) * x - (_A + f32(3.0))) * x * x + one
        c2 = ((_A + f32(2.0)) * (one - x) - (_A + f32(3.0))) * (one - x) * (one - x) + one
        w[:, d] = (c0, c1, c2, one - c0 - c1 - c2)
        idx[:, d] = np.clip(np.arange(sx - 1, sx + 3), 0, src - 1)
    return idx, w


_F = 5
"""The one factor the compiled pass takes (the fast generator's); others go through numpy."""


def _hpass(low: np.ndarray, xi: np.ndarray, xw: np.ndarray, base: np.ndarray,
           pw: np.ndarray, ph: np.ndarray, h: np.ndarray) -> None:
    """The horizontal pass into ``h`` (rows of ``low``, 5x the columns). Column ``5*l + p``
    of an interior cell (2 <= l < cells - 2) reads ``low[r, l + base[p] + j]``: computed
    phase by phase (vectorised), then interleaved; the edge columns through the clamped
    tap table."""
    rows = low.shape[0]
    dst = h.shape[1]
    cells = dst // _F
    for r in range(rows):
        src = low[r]
        for p in range(_F):
            k0 = base[p]
            w0, w1, w2, w3 = pw[p, 0], pw[p, 1], pw[p, 2], pw[p, 3]
            out = ph[p]
            for li in range(2, cells - 2):
                k = li + k0
                out[li] = ((src[k] * w0[li] + src[k + 1] * w1[li]) + src[k + 2] * w2[li]) \
                    + src[k + 3] * w3[li]
        hr = h[r]
        # all cells (the edges are overwritten below): LLVM vectorises this form only
        for li in range(cells):
            for p in range(_F):
                hr[_F * li + p] = ph[p, li]
        for d in range(0, 2 * _F):
            hr[d] = ((src[xi[0, d]] * xw[0, d] + src[xi[1, d]] * xw[1, d])
                     + src[xi[2, d]] * xw[2, d]) + src[xi[3, d]] * xw[3, d]
        for d in range(dst - 2 * _F, dst):
            hr[d] = ((src[xi[0, d]] * xw[0, d] + src[xi[1, d]] * xw[1, d])
                     + src[xi[2, d]] * xw[2, d]) + src[xi[3, d]] * xw[3, d]


def _vpass(h: np.ndarray, yi: np.ndarray, yw: np.ndarray, level: np.float32,
           out: np.ndarray) -> None:
    """The vertical pass, thresholded: ``out[y, x] = 255`` where the value exceeds ``level``."""
    rows, cols = out.shape
    for y in range(rows):
        s0, s1, s2, s3 = h[yi[0, y]], h[yi[1, y]], h[yi[2, y]], h[yi[3, y]]
        b0, b1, b2, b3 = yw[0, y], yw[1, y], yw[2, y], yw[3, y]
        o = out[y]
        for x in range(cols):
            v = s0[x] * b0 + (s1[x] * b1 + (s2[x] * b2 + s3[x] * b3))
            o[x] = 255 if v > level else 0


_compiled_hpass: Any = None
_compiled_vpass: Any = None
_preferred = False
_cached = False


def prefer_compiled() -> None:
    """Use the compiled pass in this process from now on (compiling it if numba's cache does
    not hold it yet): for callers that draw many maps. The masks are the same either way."""
    global _preferred
    _preferred = True


def _use_compiled() -> bool:
    """The default choice: numba is loaded, and the pass is preferred or already cached."""
    global _cached
    if not AVAILABLE or "numba" not in sys.modules:
        return False
    if _preferred or _cached:
        return True
    try:  # numba's index loader returns {} for a missing or stale entry (a private API)
        _cached = all(bool(d._cache._cache_file._load_index()) for d in compiled_passes())
    except Exception:
        _cached = False
    return _cached


def compiled_passes() -> tuple[Any, Any]:
    """The two passes compiled (numba dispatchers, cached on disk), made on first call."""
    global _compiled_hpass, _compiled_vpass
    if _compiled_hpass is None:
        import numba

        jit = numba.njit(cache=True, nogil=True)
        _compiled_hpass, _compiled_vpass = jit(_hpass), jit(_vpass)
    return _compiled_hpass, _compiled_vpass


class CubicThreshold:
    """``low`` (``src_px`` square, float32) upsampled ``factor`` times by OpenCV's bicubic
    and thresholded, cropped to ``size_px`` square; see the module docstring."""

    def __init__(self, *, src_px: int, factor: int, size_px: int,
                 compiled: bool | None = None) -> None:
        """``compiled``: the numba pass where it applies (factor 5) and numba is installed;
        None (default) decides at each mask (see the module docstring)."""
        if not (src_px >= 4 and factor >= 1 and 1 <= size_px <= src_px * factor):
            raise ValueError(f"bad upsample: {src_px} px x {factor} cropped to {size_px}")
        self.src_px, self.factor, self.size_px = src_px, factor, size_px
        dst = src_px * factor
        self.idx, self.w = _coefficients(src_px, dst)
        # Interior cells: every phase's taps unclamped, at the middle cell's offset.
        mid = src_px // 2
        base = np.array([self.idx[0, factor * mid + p] - mid for p in range(factor)], np.int64)

        def uniform(li: int) -> bool:
            cols = factor * li + np.arange(factor)
            return bool(np.all(self.idx[0, cols] - li == base)
                        and np.all(np.diff(self.idx[:, cols], axis=0) == 1))

        lo, hi = mid, mid
        while lo > 0 and uniform(lo - 1):
            lo -= 1
        while hi < src_px and uniform(hi):
            hi += 1
        self.base = base
        # the compiled pass: factor 5 and every cell but two at each edge uniform
        self._mode = compiled
        self._compilable = AVAILABLE and factor == _F and lo <= 2 and hi >= src_px - 2
        self.phase_w = np.ascontiguousarray(
            self.w.reshape(4, src_px, factor).transpose(2, 0, 1))  # (phase, tap, cell)
        self._ph = np.zeros((factor, src_px), np.float32)
        self._h = np.empty((src_px, dst), np.float32)
        self.yidx = np.ascontiguousarray(self.idx[:, :size_px])
        self.yw = np.ascontiguousarray(self.w[:, :size_px])

    def mask(self, low: np.ndarray, level: float) -> np.ndarray:
        """The uint8 mask (255 where the upsampled value exceeds float32(level))."""
        assert low.shape == (self.src_px, self.src_px) and low.dtype == np.float32, \
            f"expected a {self.src_px}^2 float32 field, got {low.dtype} {low.shape}"
        out = np.empty((self.size_px, self.size_px), np.uint8)
        lv = np.float32(level)
        if self._compilable and (_use_compiled() if self._mode is None else self._mode):
            hpass, vpass = compiled_passes()
            hpass(low, self.idx, self.w, self.base, self.phase_w, self._ph, self._h)
            vpass(self._h[:, : self.size_px], self.yidx, self.yw, lv, out)
            return out
        h = self._horizontal_numpy(low)[:, : self.size_px]
        t = [h[self.yidx[k]] * self.yw[k][:, None] for k in range(4)]
        np.greater(t[0] + (t[1] + (t[2] + t[3])), lv, out=out)
        out *= np.uint8(255)
        return out

    def _horizontal_numpy(self, low: np.ndarray) -> np.ndarray:
        t = [low[:, self.idx[k]] * self.w[k] for k in range(4)]
        return ((t[0] + t[1]) + t[2]) + t[3]

    def value(self, low: np.ndarray, row: int, col: int) -> np.float32:
        """The upsampled value at one pixel, with the same arithmetic as :meth:`mask`."""
        ri, rw = self.idx[:, row], self.w[:, row]
        ci, cw = self.idx[:, col], self.w[:, col]
        hs = [((low[r, ci[0]] * cw[0] + low[r, ci[1]] * cw[1]) + low[r, ci[2]] * cw[2])
              + low[r, ci[3]] * cw[3] for r in ri]
        return np.float32(hs[0] * rw[0] + (hs[1] * rw[1] + (hs[2] * rw[2] + hs[3] * rw[3])))


def quantile32(values: np.ndarray, q: float) -> float:
    """``float(np.quantile(values, q))`` for a finite float32 array, bit for bit."""
    assert values.dtype == np.float32, f"quantile32 takes float32, got {values.dtype}"
    flat = values.reshape(-1)
    n = flat.size
    if n < 2:
        return float(np.quantile(flat, q))
    # numpy's linear method: virtual index n*q + (1 - q) - 1, its floor and fraction
    virtual = n * q + (1.0 + q * (1.0 - 1.0 - 1.0)) - 1.0
    if virtual >= n - 1 or virtual < 0:
        return float(np.quantile(flat, q))
    k = int(math.floor(virtual))
    gamma = virtual - k
    # one selection (numpy partitions around four ranks) gives rank k; rank k + 1 is the
    # smallest of what lies above it
    part = np.partition(flat, k)
    lo, hi = part[k], part[k + 1:].min()
    diff = hi - lo  # float32, as numpy's _lerp with a Python-float weight
    if gamma >= 0.5:
        return float(hi - diff * np.float32(1.0 - gamma))
    return float(lo + diff * np.float32(gamma))
