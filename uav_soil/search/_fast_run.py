"""The compiled episode loop's Python driver: per-level constants, views, noise draws, and
the dispatch to the compiled steps of :mod:`uav_soil.search._fast` (see its docstring for
why the results are bit-identical to :func:`uav_soil.search.episode.run_episode`)."""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from uav_soil.search._fast import (
    _DONE,
    _REFILL,
    _STATUS_NAMES,
    AVAILABLE,
    EPISODE,
    EPISODE_CONSTANTS,
    K_HEURISTIC,
    K_NAIVE,
    K_OURS,
    _episode,
)
from uav_soil.search._fast_draws import RAW_DRAWS
from uav_soil.search.heuristic import largest_blob
from uav_soil.search.rules._blobrun import deepest_point
from uav_soil.search.rules._common import BLOB_CONSTANTS, BLOB_STATE, STEP, blob_constants
from uav_soil.world.camera import LEVELS

__all__ = ["COMPILED", "ObservationDraws", "ViewCache", "area_table", "run_fast"]

COMPILED: dict[str, int | None] = {"naive": K_NAIVE, "heuristic": K_HEURISTIC, "ours": K_OURS,
                                   "seek": None}
"""The kinds the compiled loop runs: a rule over the largest blob by its ``_fast._decide``
code, seek (None) by its own loop. Any other kind takes the plain path."""


def area_table(src_px: int, dst_px: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """How OpenCV's INTER_AREA shrinks a ``src_px`` square to ``dst_px`` (one channel):
    (mode, output index, source index, float32 weight) for :func:`_fast_view._area_resize`.

    The scale is computed as OpenCV does (1 / (dst / src)); an integer scale takes its
    block-average path (mode = the factor), a copy is mode 1, anything else (mode -1) the
    weighted path, whose per-axis weights are listed here: for each output pixel, the
    partial source pixel before, the whole ones, and the partial one after."""
    if src_px < dst_px:
        raise ValueError(f"INTER_AREA enlarges ({src_px} -> {dst_px} px) by another rule; "
                         "only shrinking is reproduced here")
    if src_px == dst_px:
        return 1, _EMPTY_I, _EMPTY_I, _EMPTY_A
    scale = 1.0 / (dst_px / src_px)
    iscale = int(round(scale))
    if abs(scale - iscale) < 2.220446049250313e-16:
        return iscale, _EMPTY_I, _EMPTY_I, _EMPTY_A
    rows: list[tuple[int, int, float]] = []  # (output, source, weight)
    for d in range(dst_px):
        f1 = d * scale
        f2 = f1 + scale
        cell = min(scale, src_px - f1)
        s2 = min(math.floor(f2), src_px - 1)
        s1 = min(math.ceil(f1), s2)
        if s1 - f1 > 1e-3:
            rows.append((d, s1 - 1, (s1 - f1) / cell))
        for sx in range(s1, s2):
            rows.append((d, sx, 1.0 / cell))
        if f2 - s2 > 1e-3:
            rows.append((d, s2, min(min(f2 - s2, 1.0), cell) / cell))
    di, si, al = zip(*rows, strict=True)
    return (-1, np.array(di, np.int64), np.array(si, np.int64),
            np.array(al, np.float64).astype(np.float32))


_EMPTY_I = np.zeros(0, np.int64)
_EMPTY_A = np.zeros(0, np.float32)


@functools.lru_cache(maxsize=32)
def _view_tables(crop: tuple[int, ...], n_img: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every level's resize table packed: (crop sides, modes, [di; si], weights, offsets)."""
    parts = [area_table(k, n_img) for k in crop]
    offsets = np.cumsum([0] + [p[1].size for p in parts]).astype(np.int64)
    tab_i = np.stack((np.concatenate([p[1] for p in parts]),
                      np.concatenate([p[2] for p in parts])))
    tab_a = np.concatenate([p[3] for p in parts]).astype(np.float32)
    out = (np.array(crop, np.int64), np.array([p[0] for p in parts], np.int64), tab_i,
           tab_a, offsets)
    for a in out:
        a.flags.writeable = False
    return out


class ViewCache:
    """The resized views one map's episodes have rendered, keyed by (crop side, x0, y0):
    INTER_AREA at a non-integer scale costs microseconds, and a map's episodes start alike.
    Make one per map (it holds views of that map only)."""

    __slots__ = ("acc", "buf", "fill", "keys", "scratch", "slots", "store")

    def __init__(self, *, image_px: int = 25, capacity: int = 4096, crop_px: int = 128
                 ) -> None:
        if capacity < 1 or image_px < 1 or crop_px < image_px:
            raise ValueError(f"ViewCache needs capacity >= 1, image_px >= 1 and crop_px >= "
                             f"image_px, got {capacity}, {image_px} and {crop_px}")
        size = 1 << (2 * capacity - 1).bit_length()  # at most half full
        self.keys = np.full(size, -1, np.int64)
        self.slots = np.zeros(size, np.int64)
        self.store = np.empty((capacity + 1, image_px, image_px), np.uint8)
        self.fill = np.zeros(1, np.int64)
        # the renderer's work space: a crop at the map's edge and two float32 rows
        self.scratch = np.zeros((crop_px, crop_px), np.uint8)
        self.buf = np.zeros(image_px, np.float32)
        self.acc = np.zeros(image_px, np.float32)


class ObservationDraws:
    """An observation stream's raw 64-bit outputs, drawn ahead as the compiled loop needs
    them, for every episode that starts from the stream's state at :meth:`start`: the
    episodes of a trial all do (common random numbers), so they share one buffer instead of
    each drawing its own numbers again. The Generator is left as it is (a copy of its state
    is drawn from). One object serves trial after trial (its buffer stays allocated).

    Only a PCG64 stream (``np.random.default_rng``'s) is read this way: its ``random()`` is
    the top 53 bits of one output; other bit generators take the plain path."""

    __slots__ = ("_buf", "_source", "raw", "uni")

    CHUNK = 1 << 14
    """Outputs drawn at a time: 26 steps of a 25 px camera (a step takes 626)."""

    def __init__(self, *, image_px: int = 25) -> None:
        self._source = np.random.PCG64()
        self._buf = np.empty(8 * self.CHUNK, np.uint64)
        self.raw = self._buf[:0]
        self.uni = np.empty((image_px, image_px))  # one observation's uniforms

    @staticmethod
    def supports(rng: np.random.Generator) -> bool:
        return RAW_DRAWS and type(rng.bit_generator) is np.random.PCG64

    def start(self, rng: np.random.Generator) -> ObservationDraws:
        """Forget what was drawn and draw from ``rng``'s current state (``rng`` stays)."""
        if not self.supports(rng):
            raise ValueError(f"raw draws need a PCG64 Generator, got {rng.bit_generator!r}")
        self._source.state = rng.bit_generator.state  # type: ignore[assignment]
        self.raw = self._buf[:0]
        self.extend()
        return self

    def extend(self) -> None:
        """Draw the next CHUNK outputs."""
        n = self.raw.size
        if n + self.CHUNK > self._buf.size:
            grown = np.empty(2 * self._buf.size, np.uint64)
            grown[:n] = self.raw
            self._buf = grown
        self._buf[n:n + self.CHUNK] = self._source.random_raw(self.CHUNK)
        self.raw = self._buf[:n + self.CHUNK]


@functools.lru_cache(maxsize=32)
def _template(config: Any, heuristic: Any, width: int, height: int
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]:
    """The episode's constants, the rules' constants (from the same Python functions the
    plain path calls), the per-level noise weight and the crop sides (all read-only)."""
    from uav_soil.search.episode import _found_count

    fp, vis = config.footprint, config.visibility
    n_img = fp.image_px
    levels = range(LEVELS + 1)
    constants = EPISODE_CONSTANTS.array(
        threshold=vis.threshold, noise_fraction=vis.noise_fraction,
        found_count=_found_count(config.found_soil_fraction, n_img * n_img),
        found_max_level=config.found_max_level, max_steps=config.max_steps,
        x_max=width - 1, y_max=height - 1, side=[fp.side_px(lv) for lv in levels])
    rule = BLOB_CONSTANTS.array(**blob_constants(heuristic, fp))
    alpha = np.array([vis.base_alpha(lv) for lv in levels], np.float64)
    for a in (constants, rule, alpha):
        a.flags.writeable = False
    return constants, rule, alpha, tuple(fp.crop_px(lv) for lv in levels)


def run_fast(world: Any, spec: Any, config: Any, heuristic: Any, waypoints: np.ndarray,
             obs_rng: np.random.Generator, policy_rng: np.random.Generator,
             views: ViewCache | None = None,
             seek: Any = None, draws: ObservationDraws | None = None,
             pattern_reads: list[int] | None = None,
             ) -> tuple[str, int, float, float, float, int] | None:
    """(status, steps, distance, x, y, level) of one episode, or None when this path does not
    cover the case (numba missing; a kind not in :data:`COMPILED`; an observation stream
    other than PCG64).

    ``views`` caches resized views between the episodes of one map; pass a fresh
    :class:`ViewCache` per map (or None).
    ``seek`` is the SeekConfig of the ``seek`` methods (default: its defaults).
    ``draws``: ``obs_rng``'s outputs drawn ahead, shared with other episodes that start from
    the same state; ``obs_rng`` is then left untouched (the caller rewinds it anyway).
    Without it ``obs_rng`` ends where :func:`run_episode` leaves it.
    ``pattern_reads``: gets appended how many waypoints the episode asked of its pattern
    (naive, heuristic and ours; nothing for seek). An episode that asked none would have
    gone the same with any pattern."""
    if not AVAILABLE or spec.kind not in COMPILED:
        return None
    kind = COMPILED[spec.kind]
    constants, rule_constants, base_alpha, crop = _template(config, heuristic, world.width_px,
                                                            world.height_px)
    n_img = config.footprint.image_px
    if min(crop) < n_img:
        return None  # a crop smaller than the image: the plain path's resize enlarges it
    side = n_img + 2
    x, y = world.center_px
    episode = EPISODE.array(x=x, y=y, level=config.start_level)
    work = np.zeros((3, side, side), np.uint8)  # thresholded image, exterior, labels
    mask = world.mask
    if views is None:
        views = ViewCache(image_px=n_img, capacity=config.max_steps + 1, crop_px=max(crop))
    if views.store.shape[1] != n_img or views.scratch.shape[0] < max(crop):
        raise ValueError(f"ViewCache of {views.store.shape[1]} px images and "
                         f"{views.scratch.shape[0]} px crops for a {n_img} px camera "
                         f"cropping up to {max(crop)} px")
    own = draws is None
    if own:
        if not ObservationDraws.supports(obs_rng):
            return None
        draws = ObservationDraws(image_px=n_img).start(obs_rng)
    assert draws is not None and draws.uni.shape == (n_img, n_img), \
        "ObservationDraws made for another camera size"
    if kind is None:
        from uav_soil.search._fast_seek import SeekRun

        used = _seek_loop(mask, episode, constants, work, draws, config, crop, base_alpha,
                          views, SeekRun(config, heuristic, seek, world, waypoints))
    else:
        # At most one decision draw per step; random(n) yields what n random() calls would.
        pol = policy_rng.random(config.max_steps + 1) if kind != K_NAIVE else _NO_DRAWS
        used, reads = _compiled_loop(mask, kind, episode, constants, rule_constants, work,
                                     waypoints, pol, draws, config, crop, base_alpha, views,
                                     heuristic.stall_steps)
        if pattern_reads is not None:
            pattern_reads.append(reads)
    if own:
        pcg = obs_rng.bit_generator
        assert isinstance(pcg, np.random.PCG64)
        pcg.advance(used)  # as if the episode had drawn from it
    ep = episode[0]
    return (_STATUS_NAMES[int(ep["status"])], int(ep["steps"]), float(ep["distance"]),
            float(ep["x"]), float(ep["y"]), int(ep["level"]))


def _compiled_loop(mask: np.ndarray, kind: int, episode: np.ndarray, constants: np.ndarray,
                   rule_constants: np.ndarray, work: np.ndarray, waypoints: np.ndarray,
                   pol: np.ndarray, draws: ObservationDraws, config: Any,
                   crop: tuple[int, ...], base_alpha: np.ndarray, views: ViewCache,
                   stall_steps: int) -> tuple[int, int]:
    """naive, heuristic and ours: the whole loop compiled; Python only for the rare
    deepest-pixel request of a C-shaped blob (the policy's own OpenCV code) and to draw more
    observation noise. Returns how many of the stream's outputs the episode used, and how
    many waypoints the rule asked of the pattern."""
    crop_k, modes, tab_i, tab_a, tab_lo = _view_tables(crop, config.footprint.image_px)
    scratch, buf, acc = views.scratch, views.buf, views.acc
    nu_sd = float(config.visibility.nu_sd)
    n = work.shape[1] * work.shape[2]
    queues = np.zeros((2, n), np.int64)  # the blob analysis' flood-fill queues
    blob = np.zeros(3)  # its area and centroid
    step = STEP.array(cos_yaw=1.0, sin_yaw=0.0)  # the campaign's camera: yaw 0
    state = BLOB_STATE.array()
    recent = np.zeros((stall_steps, 2))
    exhausted = np.zeros((config.max_steps + 1, 2))  # at most one a step
    wps = np.ascontiguousarray(waypoints, np.float64)
    cur = np.zeros(2, np.int64)  # the next output to read; observations made
    resume = False
    while True:
        code = _episode(mask, kind, resume, episode, constants, step, rule_constants, state,
                        work, queues, blob, wps, pol, recent, exhausted, draws.raw, cur,
                        draws.uni, nu_sd, base_alpha, crop_k, modes, tab_i, tab_a, tab_lo,
                        views.keys, views.slots, views.store, views.fill, scratch, buf, acc)
        resume = False
        if code == _DONE:
            return int(cur[0]), int(state["reads"][0])
        if code == _REFILL:
            draws.extend()
            continue
        binary = work[0, 1:-1, 1:-1] != 0  # _DEEPEST
        sighting = largest_blob(binary)
        assert sighting is not None, "the compiled loop asked for the deepest pixel of nothing"
        step["deep_u"][0], step["deep_v"][0] = deepest_point(binary, sighting.contour)
        resume = True


def _seek_loop(mask: np.ndarray, episode: np.ndarray, constants: np.ndarray,
               work: np.ndarray, draws: ObservationDraws, config: Any, crop: tuple[int, ...],
               base_alpha: np.ndarray, views: ViewCache, run: Any) -> int:
    """seek: the whole loop compiled (``_fast_seek.seek_episode``); Python only to draw
    more observation noise. Returns how many of the stream's outputs the episode used."""
    from uav_soil.search._fast_seek import seek_episode

    crop_k, modes, tab_i, tab_a, tab_lo = _view_tables(crop, config.footprint.image_px)
    scratch, buf, acc = views.scratch, views.buf, views.acc
    nu_sd = float(config.visibility.nu_sd)
    cur = np.zeros(2, np.int64)  # the next output to read; observations made
    step = STEP.array(cos_yaw=1.0, sin_yaw=0.0)  # the campaign's camera: yaw 0
    while True:
        code = seek_episode(mask, episode, constants, step, work, draws.raw, cur, draws.uni,
                            nu_sd, base_alpha, crop_k, modes, tab_i, tab_a, tab_lo, views.keys,
                            views.slots, views.store, views.fill, scratch, buf, acc,
                            run.constants, run.state, run.wps, run.exhausted, run.seen,
                            run.soil)
        if code != _REFILL:
            return int(cur[0])
        draws.extend()


_NO_DRAWS = np.zeros(1)
