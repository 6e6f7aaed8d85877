"""``uav-soil view RUN_DIR``: replay a finished run in the mission view."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
from typing import Any

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    p = sub.add_parser(
        "view", help="replay a finished flight (a fly --out folder) in the browser",
        description="Serve the mission view of a finished run: the map, track, scans, camera "
                    "images and events, with play, pause, speed and scrub. See docs/web.md.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="the run folder (events.jsonl, "
                   "track.csv, summary.json)")
    p.add_argument("--web", default="127.0.0.1:0", metavar="[HOST:]PORT",
                   help="where to serve (default 127.0.0.1:0, any free port)")
    p.add_argument("--basemap", default=None, metavar="FILE",
                   help="draw this georeferenced image (GeoTIFF, or PNG/JPEG with a world "
                        "file) under the field, placed by lat/lon from the run's home")
    p.set_defaults(func=run)


async def _serve(args: argparse.Namespace) -> int:
    from uav_soil.web._replay import load_run
    from uav_soil.web._server import WebServer

    replay = await asyncio.to_thread(load_run, args.run_dir, basemap=args.basemap)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            loop.add_signal_handler(sig, stop.set)
    async with WebServer(args.web, replay.state, replay=replay.replay_info(),
                         images=replay.image_png, soilmap=replay.soilmap,
                         final_state=replay.final_state(),
                         placed_basemap=replay.basemap) as server:
        print(f"replay       {replay.path}: {len(replay.timeline)} messages, "
              f"{replay.duration_s:.1f} s" + (f" ({replay.skipped_lines} unreadable lines "
                                              "skipped)" if replay.skipped_lines else ""),
              file=sys.stderr)
        print(f"web view     {server.url}", file=sys.stderr, flush=True)
        await stop.wait()
    return 0


def run(args: argparse.Namespace) -> int:
    from uav_soil.web import parse_web_address

    parse_web_address(args.web)
    return asyncio.run(_serve(args))
