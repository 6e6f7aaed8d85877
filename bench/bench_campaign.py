"""Benchmark: the campaign against a straightforward implementation of the paper.

The reference below is what a careful first implementation looks like: one trial at a time,
the paper's literal map pipeline at full resolution (float32 blur at sigma 25, normalise,
quantile threshold, closing, redraw while the centre is soil), and per step a padded crop,
cv2.resize, cv2.addWeighted with a fresh noise image, a threshold, findContours and moments,
with each episode building its own pattern. It runs the paper's four methods at both
visibilities. It is a different random stream, so only its speed is compared, never results.

    .venv/bin/python bench/bench_campaign.py [--trials N] [--workers W] [--full N]
    .venv/bin/python bench/bench_campaign.py --ratios 100 [--rounds 3]
    .venv/bin/python bench/bench_campaign.py --end-to-end 1000 [--end-to-end 5000 ...]

``--ratios N`` splits the speed-up into its parts, on one core, in-process, each side timed
once a round in alternating order: the maps alone (the reference's full-resolution pipeline,
ours with ``--generator literal``, ours with the fast generator), the episodes alone with both
sides on the same (fast) maps (ours compiled with its stand-in episodes, and ``--plain``),
and a trial end to end (map, bound and episodes; ours with either generator).

The first form prints episodes/s (one core, and all workers), µs per step and ms per map for
both, and the wall time of the full default campaign (``--full`` trials, 5 methods × 2 thetas, all
workers) through ``run_campaign``. The machine should be otherwise idle.
Figures, not a test: nothing here asserts a speed.

``--end-to-end N`` times whole commands side by side, as a user meets them: the reference as
its own process (``--reference-run N``: N trials of the paper's 4 methods x 2 thetas over all
workers, pool start included) against ``uav-soil experiment --trials N`` (the default 6
methods, so 50 % more episodes, plus the CSV, summary and figures), against the same
command with the paper's 4 methods (the reference's episodes) and against that without
figures, each run before and after the reference, and prints the wall times and ratios.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import cv2
import numpy as np

from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.runner import fast_available, run_campaign, run_trial, trial_streams
from uav_soil.search.policy import PAPER_METHODS
from uav_soil.world.soilmap import MapConfig, generate_map

THETAS = (0.7, 0.2)

# -- the straightforward reference ----------------------------------------------------------


def ref_map(rng: np.random.Generator) -> tuple[np.ndarray, int]:
    a = rng.uniform(0.05, 0.50)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (15, 15))
    draws = 0
    while True:
        draws += 1
        noise = rng.integers(0, 256, size=(1000, 1000), dtype=np.uint8).astype(np.float32)
        blur = cv2.GaussianBlur(noise, (0, 0), 25)
        blur = cv2.normalize(blur, None, 0, 255, cv2.NORM_MINMAX)
        level = np.quantile(blur, 1 - a)
        mask = np.where(blur > level, 255, 0).astype(np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)
        if mask[500, 500] == 0:
            return mask, draws


def ref_expanding_square(d: float) -> list[tuple[float, float]]:
    pts, x, y, k = [], 500.0, 500.0, 1
    dirs = ((1, 0), (0, 1), (-1, 0), (0, -1))
    while True:
        n = (k + 1) // 2
        dx, dy = dirs[(k - 1) % 4]
        for _ in range(n):
            x += dx * d
            y += dy * d
            pts.append((x, y))
        if n * d > 2 * 500 + d:
            return pts
        k += 1


def ref_lissajous() -> list[tuple[float, float]]:
    return [(500 + 480 * math.sin(3 * t), 500 + 480 * math.sin(4 * t))
            for t in np.linspace(0, 2 * math.pi, 409)[1:]]


def ref_observe(mask: np.ndarray, x: float, y: float, level: int, theta: float,
                rng: np.random.Generator) -> np.ndarray:
    side = int(math.floor(25 * (1 + 2.5 * level / 10) + 0.5))
    cx, cy = int(round(x)), int(round(y))
    x0, y0 = cx - side // 2, cy - side // 2
    crop = np.zeros((side, side), np.uint8)
    sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x0 + side, 1000), min(y0 + side, 1000)
    if sx0 < sx1 and sy0 < sy1:
        crop[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = mask[sy0:sy1, sx0:sx1]
    view = cv2.resize(crop, (25, 25), interpolation=cv2.INTER_AREA)
    alpha = 1 / (1 + math.exp(-(level / 10) / theta)) + rng.normal(0, 0.02)
    alpha = min(1.0, max(0.0, alpha))
    noise = np.where(rng.random((25, 25)) < 0.015, 255, 0).astype(np.uint8)
    blended = cv2.addWeighted(view, 1 - alpha, noise, alpha, 0)
    _, binary = cv2.threshold(blended, 39, 255, cv2.THRESH_BINARY)
    return binary


def ref_episode(mask: np.ndarray, method: str, theta: float, obs_rng: np.random.Generator,
                pol_rng: np.random.Generator) -> int:
    heuristic = method.startswith("heuristic+")
    pattern = method.split("+")[-1]
    wps = ref_expanding_square(25.0) if pattern == "expanding_square" else ref_lissajous()
    x, y, level, wi, steps = 500.0, 500.0, 5, 0, 0
    binary = ref_observe(mask, x, y, level, theta, obs_rng)
    while steps < 300:
        steps += 1
        dlevel = 0
        if not heuristic:
            wx, wy = wps[wi % len(wps)]
            wi += 1
            dx, dy, dlevel = wx - x, wy - y, (-1 if level > 0 else 0)
        else:
            contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            best, best_a = None, 0.0
            for c in contours:
                a = cv2.contourArea(c)
                if a > best_a:
                    best, best_a = c, a
            gamma = int(math.floor(25 * (1 + 2.5 * level / 10) + 0.5)) / 25
            if best is not None:
                m = cv2.moments(best)
                dx = gamma * (m["m10"] / m["m00"] - 12)
                dy = gamma * (m["m01"] / m["m00"] - 12)
                dlevel = -1 if level > 0 else 0
            elif pol_rng.random() < 1 / (1 + math.exp(-(level / 10) / theta)):
                dx = dy = 0.0
                dlevel = -1 if level > 0 else 0
            else:
                wx, wy = wps[wi % len(wps)]
                dx, dy = wx - x, wy - y
                reach = 25 * (1 + 2.5 * level / 10)
                dist = math.hypot(dx, dy)
                if dist <= reach:
                    wi += 1
                else:
                    dx, dy = dx * reach / dist, dy * reach / dist
                dlevel = 1 if level < 10 else 0
        nx, ny = x + dx, y + dy
        if not (0 <= nx <= 999 and 0 <= ny <= 999):
            return steps
        x, y, level = nx, ny, min(10, max(0, level + dlevel))
        binary = ref_observe(mask, x, y, level, theta, obs_rng)
        if level == 0 and np.count_nonzero(binary) / binary.size > 0.95:
            return steps
    return steps


def ref_trial_episodes(mask: np.ndarray, trial: int, seed: int = 12345) -> tuple[int, int]:
    """(episodes, steps) of the paper's 4 methods x 2 thetas on one map, each episode with
    fresh Generators of the trial's streams (the same streams as ``trial_streams``)."""
    _, o_seq, p_seq = np.random.SeedSequence(seed, spawn_key=(trial,)).spawn(3)
    episodes = steps = 0
    for theta in THETAS:
        for method in PAPER_METHODS:
            steps += ref_episode(mask, method, theta, np.random.default_rng(o_seq),
                                 np.random.default_rng(p_seq))
            episodes += 1
    return episodes, steps


def ref_trials(trials: range) -> tuple[int, int, float, int]:
    """(episodes, steps, map seconds, map count) over the trials."""
    cv2.setNumThreads(1)
    episodes = steps = maps = 0
    map_s = 0.0
    for t in trials:
        m_seq = np.random.SeedSequence(12345, spawn_key=(t,)).spawn(3)[0]
        t0 = time.perf_counter()
        mask, _ = ref_map(np.random.default_rng(m_seq))
        map_s += time.perf_counter() - t0
        maps += 1
        e, n = ref_trial_episodes(mask, t)
        episodes += e
        steps += n
    return episodes, steps, map_s, maps


# -- ours ------------------------------------------------------------------------------------


def ours_maps(n: int, generator: str) -> float:
    cv2.setNumThreads(1)
    cfg = MapConfig(generator=generator)  # type: ignore[arg-type]
    t0 = time.perf_counter()
    for t in range(n):
        generate_map(np.random.default_rng(trial_streams(1, t).map), config=cfg)
    return (time.perf_counter() - t0) / n


def _split(n: int, workers: int) -> list[range]:
    k = math.ceil(n / workers)
    return [range(i, min(n, i + k)) for i in range(0, n, k)]


def ours_in_process(trials: int) -> tuple[int, int, int, float]:
    """(episodes, steps, steps simulated, seconds) of the paper's 4 methods x 2 thetas, one
    process. A trial runs fewer episodes than it has rows: a naive method's serves both
    thetas, and a heuristic's that never asked its pattern for a waypoint serves the other
    pattern's too; the steps simulated are those of the episodes run."""
    from uav_soil.campaign import runner

    cv2.setNumThreads(0)
    cfg = CampaignConfig(trials=trials, seed=12345, methods=PAPER_METHODS)
    run_trial(cfg, 0)  # compile / load the numba cache
    simulated = [0]
    real = runner._episode

    def counted(*args: Any) -> tuple[str, int, float, float, float, int]:
        out = real(*args)
        simulated[0] += out[1]
        return out

    runner._episode = counted
    try:
        t0 = time.perf_counter()
        rows = [r for t in range(trials) for r in run_trial(cfg, t)]
        wall = time.perf_counter() - t0
    finally:
        runner._episode = real
    return len(rows), sum(r["steps"] for r in rows), simulated[0], wall


def _ours_on_maps(cfg: CampaignConfig, maps: dict[int, Any], use_fast: bool) -> float:
    """Seconds of ``run_trial`` over ``maps`` (trial -> SoilMap) with the map generation
    replaced by a look-up: the episodes (and each map's bound, which the reference does not
    compute), not the maps."""
    from uav_soil.campaign import runner

    real = runner.generate_map
    current = [0]
    runner.generate_map = lambda *_a, **_k: maps[current[0]]
    try:
        t0 = time.perf_counter()
        for t in maps:
            current[0] = t
            run_trial(cfg, t, use_fast=use_fast)
        return time.perf_counter() - t0
    finally:
        runner.generate_map = real


def ratios(trials: int, rounds: int) -> None:
    """The reference against ours on one core, in three parts side by side: the maps alone,
    the episodes alone on the same maps, and both (a trial end to end, in-process). Each
    round times every side once, in the opposite order to the round before (A B ... B A), so
    that a machine whose speed drifts, or that others share, weighs on both sides alike; the
    figures are each side's median over the rounds."""
    cv2.setNumThreads(1)
    cfg = CampaignConfig(trials=trials, seed=12345, methods=PAPER_METHODS)
    plain_cfg = CampaignConfig(trials=trials, seed=12345, methods=PAPER_METHODS)
    run_trial(cfg, 0)  # compile / load the numba caches (loop and upsample)
    run_trial(CampaignConfig(trials=1, seed=1, methods=PAPER_METHODS, generator="literal"), 0)
    streams = {t: trial_streams(cfg.seed, t) for t in range(trials)}
    fast_cfg, literal_cfg = MapConfig(generator="fast"), MapConfig(generator="literal")
    # the maps both sides' episodes run on: ours (fast), which are also the ones it searches
    maps = {t: generate_map(np.random.default_rng(streams[t].map), config=fast_cfg)
            for t in range(trials)}

    def timed(fn: Any) -> float:
        t0 = time.perf_counter()
        fn()
        return time.perf_counter() - t0

    def ref_maps() -> None:
        for t in range(trials):
            ref_map(np.random.default_rng(streams[t].map))

    def our_maps(mc: MapConfig) -> Any:
        return lambda: [generate_map(np.random.default_rng(streams[t].map), config=mc)
                        for t in range(trials)]

    def ref_episodes() -> None:
        for t, m in maps.items():
            ref_trial_episodes(m.mask, t)

    def ours_e2e(c: CampaignConfig) -> Any:
        return lambda: [run_trial(c, t) for t in range(trials)]

    literal_e2e = CampaignConfig(trials=trials, seed=12345, methods=PAPER_METHODS,
                                 generator="literal")
    ref_share: list[float] = []  # the reference's map time over its whole time, each round

    def _map_share(out: tuple[int, int, float, int]) -> None:
        ref_share.append(out[2])
    sides: dict[str, Any] = {
        "maps: reference": ref_maps,
        "maps: literal": our_maps(literal_cfg),
        "maps: fast": our_maps(fast_cfg),
        "episodes: reference": ref_episodes,
        "episodes: ours": lambda: _ours_on_maps(cfg, maps, True),
        "episodes: ours --plain": lambda: _ours_on_maps(plain_cfg, maps, False),
        "end to end: reference": lambda: _map_share(ref_trials(range(trials))),
        "end to end: ours": ours_e2e(cfg),
        "end to end: ours, literal maps": ours_e2e(literal_e2e),
    }
    times: dict[str, list[float]] = {k: [] for k in sides}
    for r in range(rounds):
        for k in (list(sides) if r % 2 == 0 else list(reversed(sides))):
            times[k].append(timed(sides[k]))
    # (the reference's own clock on its maps, within each end-to-end run)
    share = [m / t for m, t in zip(ref_share, times["end to end: reference"], strict=True)]
    med = {k: float(np.median(v)) for k, v in times.items()}

    def ms(k: str) -> str:
        v = times[k]
        return (f"{med[k] / trials * 1e3:.2f} ms/trial "
                f"({min(v) / trials * 1e3:.2f}-{max(v) / trials * 1e3:.2f})")

    def ratio(a: str, b: str) -> str:
        per_round = [x / y for x, y in zip(times[a], times[b], strict=True)]
        return (f"{med[a] / med[b]:.2f}x (rounds {min(per_round):.2f}-"
                f"{max(per_round):.2f}x)")

    print(f"{trials} trials of the paper's 4 methods x 2 thetas, one core, {rounds} rounds "
          f"alternated; load average before {os.getloadavg()[0]:.1f}", flush=True)
    for k in sides:
        print(f"  {k:32s} {ms(k)}")
    print(f"maps alone (fast generator vs literal): {ratio('maps: literal', 'maps: fast')}; "
          f"reference vs fast: {ratio('maps: reference', 'maps: fast')}; "
          f"reference vs literal: {ratio('maps: reference', 'maps: literal')}")
    print(f"episodes alone, same maps (reference vs ours): "
          f"{ratio('episodes: reference', 'episodes: ours')}; "
          f"of which --plain vs compiled with stand-ins: "
          f"{ratio('episodes: ours --plain', 'episodes: ours')}; "
          f"reference vs --plain: {ratio('episodes: reference', 'episodes: ours --plain')}")
    print(f"end to end (reference vs ours): {ratio('end to end: reference', 'end to end: ours')}"
          f"; with the literal generator: "
          f"{ratio('end to end: reference', 'end to end: ours, literal maps')}; the "
          f"reference spends {float(np.median(share)):.0%} of its time on maps "
          f"({min(share):.0%}-{max(share):.0%})")
    print(f"load average after {os.getloadavg()[0]:.1f}")


def reference_run(trials: int, workers: int) -> int:
    """The reference as a command: all trials over a process pool; returns its episodes."""
    with ProcessPoolExecutor(workers) as pool:
        return sum(p[0] for p in pool.map(ref_trials, _split(trials, workers)))


def _timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def end_to_end(trials: int, workers: int) -> None:
    """The reference command against ``uav-soil experiment`` three ways: its default (6
    methods, CSV, summary, figures), the reference's episodes (the paper's 4 methods) with
    the same outputs, and those without the figures (the reference draws none). Ours run
    before and after the reference, which takes minutes: the machine's speed drifts, so
    the ratio uses the mean of the two."""
    default = CampaignConfig(trials=trials)
    per_trial = len(default.methods) * len(default.thetas)
    with tempfile.TemporaryDirectory() as d:
        # warm numba's cache first, as a second run of a user's would be
        subprocess.run([sys.executable, "-m", "uav_soil.cli", "experiment", "--warm"],
                       check=True, capture_output=True)
        base = [sys.executable, "-m", "uav_soil.cli", "experiment", "--trials", str(trials),
                "--workers", str(workers), "--quiet"]
        commands = {
            "default": [*base, "--out", f"{d}/default"],
            "paper": [*base, "--out", f"{d}/paper", "--methods", *PAPER_METHODS],
            "bare": [*base, "--out", f"{d}/bare", "--methods", *PAPER_METHODS,
                     "--no-figures"],
        }
        before = {k: _timed(c) for k, c in commands.items()}
        ref = _timed([sys.executable, __file__, "--reference-run", str(trials), "--workers",
                      str(workers)])
        after = {k: _timed(c) for k, c in commands.items()}
    n_ref = len(PAPER_METHODS) * len(THETAS) * trials
    t = {k: (before[k] + after[k]) / 2 for k in commands}

    def runs(k: str) -> str:
        return f"{t[k]:.2f} s ({before[k]:.2f} / {after[k]:.2f}): {ref / t[k]:.1f}x"

    print(f"end to end, {trials} trials, {workers} workers: reference {ref:.1f} s "
          f"({n_ref} episodes); `uav-soil experiment --trials {trials}` "
          f"({per_trial * trials} episodes, CSV, summary and figures) {runs('default')}; "
          f"the paper's 4 methods ({n_ref} episodes, as the reference) {runs('paper')}; "
          f"the same without figures {runs('bare')}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=30,
                    help="reference trials (ours runs 10x as many)")
    ap.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--full", type=int, default=5000,
                    help="trials of the full default campaign (0 to skip)")
    ap.add_argument("--end-to-end", type=int, action="append", default=[], metavar="N",
                    help="time the reference command against `uav-soil experiment` at N "
                    "trials (repeatable) and exit")
    ap.add_argument("--ratios", type=int, default=None, metavar="N",
                    help="the three ratios on one core over N trials (maps alone, episodes "
                    "alone on the same maps, end to end) and exit")
    ap.add_argument("--rounds", type=int, default=3,
                    help="--ratios: rounds, each side once a round in alternating order")
    ap.add_argument("--reference-run", type=int, default=None, metavar="N",
                    help=argparse.SUPPRESS)
    args = ap.parse_args()
    w, n = args.workers, args.trials
    if args.reference_run is not None:
        reference_run(args.reference_run, w)
        return
    if args.ratios is not None:
        ratios(args.ratios, args.rounds)
        return
    if args.end_to_end:
        for trials in args.end_to_end:
            end_to_end(trials, w)
        return
    print(f"the paper's 4 methods x 2 thetas; reference {n} trials (x2 on all workers), "
          f"ours {10 * n} (x4 on all workers); "
          f"numba loop: {'yes' if fast_available() else 'no'}")

    # One core.
    t0 = time.perf_counter()
    r_ep, r_steps, r_map_s, r_maps = ref_trials(range(n))
    r_wall1 = time.perf_counter() - t0
    o_ep, o_steps, o_simulated, o_wall1 = ours_in_process(10 * n)
    o_map = ours_maps(4 * n, "fast")
    r_step_us = (r_wall1 - r_map_s) / r_steps * 1e6
    o_step_us = (o_wall1 - o_map * 10 * n) / o_simulated * 1e6

    # All workers.
    t0 = time.perf_counter()
    with ProcessPoolExecutor(w) as pool:
        parts = list(pool.map(ref_trials, _split(2 * n, w)))
    r_wall = time.perf_counter() - t0
    r_ep_w = sum(p[0] for p in parts)
    # 40x the reference's trials so that the pool's start-up (~0.5 s) is amortised as it is
    # in a real campaign.
    cfg = CampaignConfig(trials=40 * n, seed=12345, methods=PAPER_METHODS)
    run_campaign(CampaignConfig(trials=2 * w, seed=1), workers=w)  # warm numba's cache
    t0 = time.perf_counter()
    o_ep_w = len(run_campaign(cfg, workers=w))
    o_wall = time.perf_counter() - t0

    print(f"{'':10s} {'ep/s 1 core':>12s} {f'ep/s {w} workers':>15s} {'us/step':>8s} "
          f"{'ms/map':>7s} {'steps/ep':>9s}")
    print(f"{'reference':10s} {r_ep / r_wall1:12.0f} {r_ep_w / r_wall:15.0f} "
          f"{r_step_us:8.1f} {r_map_s / r_maps * 1e3:7.1f} {r_steps / r_ep:9.1f}")
    print(f"{'ours':10s} {o_ep / o_wall1:12.0f} {o_ep_w / o_wall:15.0f} {o_step_us:8.1f} "
          f"{o_map * 1e3:7.1f} {o_steps / o_ep:9.1f}")
    print(f"speed-up: {(o_ep / o_wall1) / (r_ep / r_wall1):.1f}x on one core, "
          f"{(o_ep_w / o_wall) / (r_ep_w / r_wall):.1f}x with {w} workers "
          f"(us/step: per step simulated, map generation excluded; ours simulated "
          f"{o_simulated / o_steps:.0%} of its rows' steps, the rest are episodes that stand "
          "for others)")
    print(f"ours, literal generator: {ours_maps(5, 'literal') * 1e3:.1f} ms/map")

    if args.full:
        cfg = CampaignConfig(trials=args.full, seed=0)
        t0 = time.perf_counter()
        rows = run_campaign(cfg, workers=w)
        wall = time.perf_counter() - t0
        print(f"full default campaign: {args.full} trials, {len(rows)} episodes "
              f"({sum(r['method'] in PAPER_METHODS for r in rows)} of the paper's methods, "
              f"the rest ours and seek) "
              f"in {wall:.1f} s wall, {len(rows) / wall:.0f} episodes/s, {w} workers")


if __name__ == "__main__":
    main()
