"""The compiled loop's observation draws, read off a PCG64 stream's raw 64-bit outputs:
numpy's standard_normal (its ziggurat, with the tables numba ships) and its 53-bit
``random()``, the same numbers in the same order as the Generator gives."""

from __future__ import annotations

import math

import numpy as np

from uav_soil.search._jit import AVAILABLE
from uav_soil.search._jit import njit as _njit
from uav_soil.search._jit import njit_inline as _njit_inline

__all__ = ["RAW_DRAWS"]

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
