"""A short visiting order: a nearest-neighbour tour improved by 2-opt, on any distance matrix.

The tour starts and ends at node 0 (home); the distances may be in-field path lengths
(:meth:`uav_soil.field.FieldShape.path_graph`), so a tour around a hole is costed by the way
it is flown, not by the straight line.
"""

from __future__ import annotations

import numpy as np

from uav_soil.errors import ConfigError

__all__ = ["nearest_neighbour_tour", "tour_length", "two_opt"]


def _check(dist: np.ndarray) -> np.ndarray:
    d = np.asarray(dist, dtype=np.float64)
    if d.ndim != 2 or d.shape[0] != d.shape[1] or d.shape[0] < 1:
        raise ConfigError(f"a distance matrix must be square and non-empty, got {d.shape}")
    if np.isnan(d).any() or (d < 0).any():
        raise ConfigError("distances must be >= 0 (inf for unreachable)")
    return d


def tour_length(dist: np.ndarray, order: np.ndarray | list[int]) -> float:
    """Length of the closed tour 0 → order... → 0 (``order`` starts with 0)."""
    o = np.asarray(order, dtype=np.intp)
    return float(dist[o, np.roll(o, -1)].sum())


def nearest_neighbour_tour(dist: np.ndarray) -> np.ndarray:
    """From node 0, always to the nearest node not yet visited. An unreachable node (all
    distances inf) is refused."""
    d = _check(dist)
    n = d.shape[0]
    order = [0]
    left = np.ones(n, bool)
    left[0] = False
    cur = 0
    for _ in range(n - 1):
        cand = np.where(left, d[cur], np.inf)
        nxt = int(np.argmin(cand))
        if not np.isfinite(cand[nxt]):
            raise ConfigError(f"{int(left.sum())} points cannot be reached inside the field")
        order.append(nxt)
        left[nxt] = False
        cur = nxt
    return np.asarray(order, dtype=np.intp)


def two_opt(dist: np.ndarray, order: np.ndarray, *, max_passes: int = 50) -> np.ndarray:
    """Improve a closed tour (node 0 stays first) by reversing segments while that shortens
    it (first improvement per position, vectorised over the second edge)."""
    d = _check(dist)
    o = np.asarray(order, dtype=np.intp).copy()
    n = len(o)
    if n < 4:
        return o
    for _ in range(max_passes):
        improved = False
        for i in range(0, n - 2):
            a, b = o[i], o[i + 1]
            js = np.arange(i + 2, n if i > 0 else n - 1)
            c, e = o[js], o[(js + 1) % n]
            delta = d[a, c] + d[b, e] - d[a, b] - d[c, e]
            k = int(np.argmin(delta))
            if delta[k] < -1e-9:
                j = int(js[k])
                o[i + 1:j + 1] = o[i + 1:j + 1][::-1].copy()
                improved = True
        if not improved:
            break
    return o
