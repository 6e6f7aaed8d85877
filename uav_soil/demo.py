"""``uav-soil demo``: one episode drawn over its map (the paper's Figure 1).

``--seed N`` draws the same soil map as ``uav-soil fly --sim --seed N`` and ``sim-vehicle
--seed N`` with the default 1000 px map (``numpy.random.default_rng(N)`` into
:func:`~uav_soil.world.generate_map`); the episode itself is not the flight: the demo moves
in the paper's pixel steps with seeded observation noise, the flight through a simulated
vehicle and camera.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from uav_soil.argtypes import DEFAULT_SEED, finite_float, path_arg, seed
from uav_soil.errors import ConfigError, MapError
from uav_soil.search.episode import EpisodeConfig, EpisodeResult, run_episode
from uav_soil.search.policy import HeuristicConfig, MethodSpec
from uav_soil.world.soilmap import MapConfig, SoilMap, generate_map, load_map_png
from uav_soil.world.visibility import VisibilityModel

__all__ = ["draw_episode", "register", "run"]


def register(sub: Any) -> None:
    p = sub.add_parser("demo", help="run one search episode and draw it over its map",
                       description="Run one simulated search episode and draw its track, "
                       "scans, start and found point over the soil map (the paper's Fig. 1).")
    p.add_argument("--seed", type=seed, default=DEFAULT_SEED,
                   help=f"seed of the map and the episode, >= 0 (default {DEFAULT_SEED}); the map "
                        "is the one `uav-soil fly --sim --seed N` flies over")
    p.add_argument("--method", default="ours+lissajous",
                   help="search method, e.g. heuristic+lissajous (default: ours+lissajous)")
    p.add_argument("--theta", type=finite_float, default=0.7,
                   help="visibility factor (0.7 high, 0.2 low)")
    p.add_argument("--abundance", type=finite_float, default=None,
                   help="target soil fraction (default: drawn from U(0.05, 0.5))")
    p.add_argument("--map", type=path_arg, default=None, help="use a PNG soil mask instead")
    p.add_argument("--out", type=path_arg, default=Path("runs/demo"), help="output folder")
    p.add_argument("--json", action="store_true",
                   help="print the summary as one JSON line instead of the report")
    p.set_defaults(func=run)


PAPER_M_PER_PX = 0.1
"""The paper missions' scale (1000 px = 100 m), used to state the report's distances in metres."""


def _report(summary: dict[str, Any], world: SoilMap) -> str:
    code = 0 if summary["status"] == "found" else 1
    m = PAPER_M_PER_PX
    lines = [
        f"status       {summary['status']} (exit {code})",
        f"method       {summary['method']}, θ = {summary['theta']}, seed {summary['seed']}",
        f"map          {world.width_px} × {world.height_px} px, soil "
        f"{100 * summary['abundance']:.1f} %",
        f"steps        {summary['steps']}, distance {summary['distance_px']:.0f} px "
        f"({summary['distance_px'] * m:.1f} m at the paper missions' {m} m/px)",
        f"end          x {summary['final_x']:.0f} px, y {summary['final_y']:.0f} px, level "
        f"{summary['final_level']}",
        f"picture      {summary['picture']}",
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    try:
        spec = MethodSpec.parse(args.method)
    except ConfigError as exc:
        raise ConfigError(f"--method: {exc}") from exc
    try:
        vis = VisibilityModel(theta=args.theta)  # rejects theta <= 0
    except ConfigError as exc:
        raise ConfigError(f"--theta: {exc}") from exc
    if args.abundance is not None and not 0.0 < args.abundance < 1.0:
        raise ConfigError(f"--abundance must be in (0, 1), got {args.abundance}")
    if args.map is not None:
        try:
            world = load_map_png(args.map)
        except MapError as exc:
            raise ConfigError(f"--map: {exc}") from exc
    else:  # the simulator's recipe (sim_vehicle.world.World): one seed, one map
        world = generate_map(np.random.default_rng(args.seed), config=MapConfig(),
                             abundance=args.abundance)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {args.out}: cannot create it: {exc.strerror or exc}") from exc
    obs_rng, policy_rng = (np.random.default_rng(s)
                           for s in np.random.SeedSequence(args.seed).spawn(3)[1:])
    cfg = EpisodeConfig(visibility=vis)
    result = run_episode(world, spec, config=cfg, obs_rng=obs_rng, policy_rng=policy_rng,
                         record=True, heuristic=HeuristicConfig(theta=args.theta))
    png = args.out / "demo.png"
    draw_episode(world, result, cfg, png, title=f"{spec.name}, θ = {args.theta}, "
                 f"seed {args.seed}: {result.status} in {result.steps} steps")
    summary = {"seed": args.seed, "method": spec.name, "theta": args.theta,
               "abundance": world.abundance, "status": result.status, "steps": result.steps,
               "distance_px": round(result.distance_px, 2), "final_x": result.final_x,
               "final_y": result.final_y, "final_level": result.final_level,
               "picture": str(png)}
    (args.out / "demo.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary) if args.json else _report(summary, world))
    return 0 if result.status == "found" else 1


def draw_episode(world: SoilMap, result: EpisodeResult, cfg: EpisodeConfig, path: Path, *,
                 title: str = "") -> None:
    """Draw a recorded episode: soil, footprints of the scans, track, start and end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch, Rectangle

    from uav_soil._style import FOUND, HOME, NOT_SOIL, SCAN, TRACK, soil_cmap, soil_legend_handles

    assert result.track is not None, "draw_episode needs a result recorded with record=True"
    fig, ax = plt.subplots(figsize=(7, 7.4), dpi=110)
    ax.imshow(world.mask, cmap=soil_cmap(), vmin=0, vmax=255, interpolation="nearest")
    track = result.track
    for x, y, level in track:
        side = cfg.footprint.crop_px(int(level))
        ax.add_patch(Rectangle((x - side / 2, y - side / 2), side, side, fill=False,
                               lw=0.5, ec=SCAN, alpha=0.8))
    ax.plot(track[:, 0], track[:, 1], "-", color=TRACK, lw=1.4, label="track")
    ax.plot(track[0, 0], track[0, 1], "^", ms=10, mfc=HOME, mec="black", mew=1.2,
            label="start")
    end_style = "*" if result.status == "found" else "X"
    ax.plot(track[-1, 0], track[-1, 1], end_style, ms=16, color=FOUND, mec="black",
            label=result.status)
    ax.set_xlim(0, world.width_px)
    ax.set_ylim(world.height_px, 0)
    ax.set_xlabel("x (px, east)")
    ax.set_ylabel("y (px, south)")
    ax.set_title(title, fontsize=9)
    handles, _ = ax.get_legend_handles_labels()
    handles[1:1] = [Patch(fc=NOT_SOIL, ec=SCAN, label="scans (footprints)")]
    ax.legend(handles=[*soil_legend_handles(), *handles], loc="upper center",
              bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
