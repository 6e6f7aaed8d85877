"""Run a campaign: every method × visibility on the same maps and noise (common random numbers).

Trial ``i`` owns ``SeedSequence(seed, spawn_key=(i,))``, spawned into three streams: the map,
the observation noise and the policy's decisions. Each method × theta episode of a trial gets
fresh Generators from the same three child seeds, so all of them see the same map and the
same noise draws, and a trial can be re-run alone from its ``seed`` column (``S/i``). Results
do not depend on the worker count or the backend: batches are pure functions of the config
and the trial indices, and rows are sorted before they are written.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

import numpy as np

from uav_soil.campaign.config import CampaignConfig
from uav_soil.errors import ConfigError
from uav_soil.search import _fast
from uav_soil.search._fast_run import ObservationDraws, ViewCache, run_fast
from uav_soil.search.bound import search_bound
from uav_soil.search.episode import EpisodeConfig, _found_count, run_episode
from uav_soil.search.patterns import PatternConfig, make_pattern
from uav_soil.search.policy import HeuristicConfig, MethodSpec
from uav_soil.search.seek import SeekConfig
from uav_soil.world._upsample import prefer_compiled
from uav_soil.world.camera import LEVELS
from uav_soil.world.soilmap import MapConfig, SoilMap, generate_map
from uav_soil.world.visibility import VisibilityModel

__all__ = ["COLUMNS", "TrialStreams", "batches", "run_batch", "run_campaign", "run_trial",
           "trial_streams"]

COLUMNS = ("trial", "seed", "method", "theta", "belief_theta", "abundance", "target_abundance",
           "map_draws", "status", "steps", "distance", "final_x", "final_y", "final_level",
           "bound_steps", "bound_distance")
"""The CSV columns, one row per episode. ``theta`` is the world's visibility,
``belief_theta`` the policy's; ``distance`` is in map px (height as footprint side); ``seed``
is ``ROOT/TRIAL``: ``SeedSequence(ROOT, spawn_key=(TRIAL,))``. ``bound_steps`` and
``bound_distance`` are the map's full-knowledge limit (uav_soil.search.bound; empty when no
true find is within reach)."""

Row = dict[str, Any]


@dataclass(frozen=True)
class TrialStreams:
    """The three independent seed streams of one trial."""

    map: np.random.SeedSequence
    """Draws the soil map (abundance, noise field, redraws)."""
    observation: np.random.SeedSequence
    """Draws the visibility noise of every observation."""
    policy: np.random.SeedSequence
    """Draws the heuristic's dive/explore decisions."""


def trial_streams(seed: int, trial: int) -> TrialStreams:
    """The seed streams of trial ``trial`` under the root seed ``seed``."""
    child = np.random.SeedSequence(seed, spawn_key=(trial,))
    m, o, p = child.spawn(3)
    return TrialStreams(m, o, p)


class _Setup:
    """Per-process objects derived from a config (patterns are costly to build per episode)."""

    def __init__(self, cfg: CampaignConfig, use_fast: bool = True) -> None:
        self.cfg = cfg
        self.use_fast = use_fast and fast_available()
        prefer_compiled()  # thousands of maps (the same masks; --plain is about episodes)
        self.map_config = MapConfig(generator=cfg.generator)
        if cfg.lissajous_ratio == "golden":
            self.patterns = PatternConfig.irrational()
        else:
            self.patterns = PatternConfig()
        self.specs = [MethodSpec.parse(m) for m in cfg.methods]
        self.episode_configs = {
            t: EpisodeConfig(max_steps=cfg.max_steps,
                             visibility=VisibilityModel.preset(cfg.visibility, t))
            for t in cfg.thetas
        }
        self.heuristics = {
            t: HeuristicConfig(theta=t, on_sighting=cfg.on_sighting, f_means=cfg.f_means)
            for t in {*cfg.thetas, *cfg.belief_thetas}
        }
        # A naive method's episode under a theta that differs from an earlier one only where
        # a naive method cannot see it (the paper's two thetas) is that one's: run it once.
        self.naive_twin = {
            t: next(u for u in cfg.thetas
                    if self.episode_configs[u].naive_outcome_equals(self.episode_configs[t]))
            for t in cfg.thetas
        }
        self.seek = SeekConfig()
        self.draws = ObservationDraws(image_px=next(iter(self.episode_configs.values()))
                                      .footprint.image_px)
        self._waypoints: dict[tuple[str, int, int], np.ndarray] = {}

    def waypoints(self, spec: MethodSpec, world: SoilMap) -> np.ndarray:
        key = (spec.pattern, world.width_px, world.height_px)
        wp = self._waypoints.get(key)
        if wp is None:
            bounds = (0.0, 0.0, float(world.width_px - 1), float(world.height_px - 1))
            wp = make_pattern(spec.pattern, self.patterns, world.center_px, bounds)
            wp.flags.writeable = False
            self._waypoints[key] = wp
        return wp


_SETUPS: dict[str, _Setup] = {}


def _setup(cfg: CampaignConfig, use_fast: bool) -> _Setup:
    key = repr((cfg, use_fast))
    s = _SETUPS.get(key)
    if s is None:
        _SETUPS.clear()
        s = _SETUPS[key] = _Setup(cfg, use_fast)
    return s


def fast_available() -> bool:
    """Whether the compiled episode loop (numba) is installed."""
    return _fast.AVAILABLE


_VIEWS_PER_MAP = 4096
"""Views one map's episodes may cache (~2.5 MB); a map's 12 episodes see a few hundred."""


def run_trial(cfg: CampaignConfig, trial: int, *, use_fast: bool = True) -> list[Row]:
    """All method × theta (× belief) episodes of one trial, in config order (theta outer,
    then belief, then method), each with the map's full-knowledge bound.

    ``use_fast=False`` runs every episode through :func:`run_episode` (same results)."""
    s = _setup(cfg, use_fast)
    streams = trial_streams(cfg.seed, trial)
    world = generate_map(np.random.default_rng(streams.map), config=s.map_config)
    ep0 = s.episode_configs[cfg.thetas[0]]
    fp = ep0.footprint
    bound = search_bound(world.mask, world.center_px, footprint=fp,
                         found_min_soil=_found_count(ep0.found_soil_fraction,
                                                     fp.image_px * fp.image_px),
                         start_level=ep0.start_level, found_max_level=ep0.found_max_level,
                         max_steps=ep0.max_steps)
    obs_rng = np.random.default_rng(streams.observation)
    policy_rng = np.random.default_rng(streams.policy)
    obs_state, policy_state = obs_rng.bit_generator.state, policy_rng.bit_generator.state
    # the observation noise every compiled episode reads: drawn once, not once an episode
    draws = (s.draws.start(obs_rng) if s.use_fast and ObservationDraws.supports(obs_rng)
             else None)
    rows: list[Row] = []
    # Episodes that stand for others (the same result, bit for bit, without running them):
    # a naive method's under a theta it cannot tell apart (Setup.naive_twin) and under any
    # belief, which it ignores; and a heuristic's or ours' that never asked its pattern for
    # a waypoint, for the same kind with the other patterns. The plain path (use_fast=False)
    # runs every episode: it is what the compiled loop and these stand-ins are tested against.
    ran: dict[tuple[Any, ...], tuple[str, int, float, float, float, int]] = {}
    reads: list[int] = []
    views = ViewCache(image_px=fp.image_px, capacity=_VIEWS_PER_MAP,  # this map's episodes
                      crop_px=fp.crop_px(LEVELS))
    for theta in cfg.thetas:
        for belief in cfg.belief_thetas or (theta,):
            heuristic = s.heuristics[belief]
            for spec in s.specs:
                naive = spec.kind == "naive"
                key = ((spec.name, s.naive_twin[theta]) if naive
                       else (spec.kind, theta, belief))
                fast = ran.get(key)
                if fast is None:
                    reads.clear()
                    fast = _episode(s, world, spec, theta, heuristic, obs_rng, policy_rng,
                                    obs_state, policy_state, views, draws, reads)
                    if s.use_fast and (naive or reads == [0]):
                        ran[key] = fast
                status, steps, dist, fx, fy, flevel = fast
                rows.append({
                    "trial": trial, "seed": f"{cfg.seed}/{trial}", "method": spec.name,
                    "theta": theta, "belief_theta": belief, "abundance": world.abundance,
                    "target_abundance": world.target_abundance, "map_draws": world.draws,
                    "status": status, "steps": steps, "distance": dist,
                    "final_x": fx, "final_y": fy, "final_level": flevel,
                    "bound_steps": bound.steps, "bound_distance": bound.distance_px,
                })
    return rows


def _episode(s: _Setup, world: SoilMap, spec: MethodSpec, theta: float,
             heuristic: HeuristicConfig, obs_rng: np.random.Generator,
             policy_rng: np.random.Generator, obs_state: Mapping[str, Any],
             policy_state: Mapping[str, Any], views: ViewCache, draws: ObservationDraws | None,
             pattern_reads: list[int]) -> tuple[str, int, float, float, float, int]:
    """One episode of a trial: (status, steps, distance, x, y, level). The compiled loop
    appends to ``pattern_reads`` how many waypoints it asked of the pattern."""
    # Every episode starts both streams afresh (common random numbers): the same
    # Generators rewound, as new ones would be but cheaper to hand to numba.
    obs_rng.bit_generator.state = obs_state
    policy_rng.bit_generator.state = policy_state
    wps = s.waypoints(spec, world)
    # The compiled loop gives run_episode's results bit for bit (tests/campaign) for every
    # method when numba is installed.
    fast = run_fast(world, spec, s.episode_configs[theta], heuristic, wps, obs_rng,
                    policy_rng, views, seek=s.seek, draws=draws,
                    pattern_reads=pattern_reads) if s.use_fast else None
    if fast is None:
        r = run_episode(world, spec, config=s.episode_configs[theta], obs_rng=obs_rng,
                        policy_rng=policy_rng, heuristic=heuristic, waypoints=wps,
                        seek=s.seek)
        fast = (r.status, r.steps, r.distance_px, r.final_x, r.final_y, r.final_level)
    return fast


def run_batch(cfg_json: dict[str, Any], trials: Sequence[int], use_fast: bool = True
              ) -> list[Row]:
    """One task: a batch of trials (the config travels as JSON so any backend can ship it)."""
    cfg = CampaignConfig.from_json(cfg_json)
    rows: list[Row] = []
    for t in trials:
        rows.extend(run_trial(cfg, t, use_fast=use_fast))
    return rows


def batches(indices: Sequence[int], workers: int, batch_size: int | None = None
            ) -> list[tuple[int, ...]]:
    """Split trial indices into batches: about 16 per worker, 1..64 trials each."""
    if batch_size is None:
        batch_size = max(1, min(64, math.ceil(len(indices) / (16 * workers))))
    if batch_size < 1:
        raise ConfigError(f"batch size must be >= 1, got {batch_size}")
    return [tuple(indices[i:i + batch_size]) for i in range(0, len(indices), batch_size)]


_FORK_SAFE = False
"""Set by :func:`allow_fork`: this process never ran OpenCV's thread pool, so workers can be
forked from it directly (and start with its imports and compiled code) instead of from the
fork server."""


def allow_fork() -> None:
    """Make this process safe to fork workers from: call before its first cv2 call (it turns
    OpenCV's thread pool off, as the workers have it; a child forked from a process whose
    pool ran can deadlock in its first cv2 call)."""
    global _FORK_SAFE
    import cv2

    cv2.setNumThreads(0)
    _FORK_SAFE = True


def _init_worker() -> None:
    # One OpenCV thread per process: the processes already fill the cores.
    import cv2

    cv2.setNumThreads(0)


def _iter_local(cfg_json: dict[str, Any], parts: list[tuple[int, ...]], workers: int,
                use_fast: bool) -> Iterator[tuple[int, list[Row]]]:
    workers = min(workers, len(parts))  # a process per batch at most; one batch runs here
    if workers <= 1:
        for part in parts:
            yield len(part), run_batch(cfg_json, part, use_fast)
        return
    # forkserver unless allow_fork() was called: a forked child of a process whose OpenCV
    # thread pool already ran can deadlock in its first cv2 call. Forking saves the server's
    # start (a fresh interpreter importing numpy, OpenCV and numba: most of a second).
    ctx: Any
    if _FORK_SAFE:
        ctx = multiprocessing.get_context("fork")
    else:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["uav_soil.campaign.runner", "uav_soil.campaign._warm"])
    with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker,
                             mp_context=ctx) as pool:
        pending: set[Future[list[Row]]] = set()
        sizes: dict[Future[list[Row]], int] = {}
        todo = iter(parts)
        # Keep a bounded queue in flight so a Ctrl-C does not leave thousands of tasks queued.
        for part in todo:
            f = pool.submit(run_batch, cfg_json, part, use_fast)
            pending.add(f)
            sizes[f] = len(part)
            if len(pending) >= 4 * workers:
                break
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield sizes.pop(f), f.result()
                nxt = next(todo, None)
                if nxt is not None:
                    g = pool.submit(run_batch, cfg_json, nxt, use_fast)
                    pending.add(g)
                    sizes[g] = len(nxt)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise ConfigError("--backend ray needs Ray: pip install 'uav-soil[ray]'") from exc
    return ray


def _iter_ray(cfg_json: dict[str, Any], parts: list[tuple[int, ...]], workers: int,
              address: str | None, use_fast: bool) -> Iterator[tuple[int, list[Row]]]:
    ray = _import_ray()
    started = False
    if not ray.is_initialized():
        # A cluster's workers need uav-soil installed in the same version.
        if address:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     logging_level=logging.WARNING)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(run_batch)
        refs = {remote.remote(cfg_json, part, use_fast): len(part) for part in parts}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield refs[ref], ray.get(ref)
    finally:
        if started:
            ray.shutdown()


def run_campaign(cfg: CampaignConfig, *, workers: int = 1, backend: str = "local",
                 address: str | None = None, batch_size: int | None = None,
                 progress: Callable[[int], None] | None = None,
                 use_fast: bool = True) -> list[Row]:
    """Run the campaign and return its rows sorted by (trial, theta, method) in config order.

    ``progress(n)`` is called with the number of trials each finished batch held;
    ``use_fast=False`` runs every episode through run_episode (same rows, slower).
    """
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if backend not in ("local", "ray"):
        raise ConfigError(f"--backend must be 'local' or 'ray', got {backend!r}")
    cfg_json = cfg.to_json()
    parts = batches(cfg.trial_indices, workers, batch_size)
    it: Iterable[tuple[int, list[Row]]]
    if backend == "ray":
        it = _iter_ray(cfg_json, parts, workers, address, use_fast)
    else:
        it = _iter_local(cfg_json, parts, workers, use_fast)
    rows: list[Row] = []
    for n, part_rows in it:
        rows.extend(part_rows)
        if progress is not None:
            progress(n)
    return sort_rows(rows, cfg)


def _belief(r: Row) -> float:
    b = r.get("belief_theta")
    return float(r["theta"]) if b is None else float(b)


def sort_rows(rows: list[Row], cfg: CampaignConfig) -> list[Row]:
    m_order = {m: i for i, m in enumerate(cfg.method_names)}
    t_order = {t: i for i, t in enumerate(cfg.thetas)}
    b_order = {t: i for i, t in enumerate(cfg.belief_thetas)}
    return sorted(rows, key=lambda r: (r["trial"], t_order[r["theta"]],
                                       b_order.get(_belief(r), 0),
                                       m_order[r["method"]]))


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else (os.cpu_count() or 1))
