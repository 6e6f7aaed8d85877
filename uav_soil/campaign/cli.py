"""``uav-soil experiment`` (the Monte Carlo campaign) and ``uav-soil fidelity`` (the paper
fidelity report generated from a campaign directory)."""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

from uav_soil.argtypes import int_in, path_arg
from uav_soil.argtypes import seed as _seed
from uav_soil.campaign.config import PAPER_THETAS, CampaignConfig
from uav_soil.errors import ConfigError
from uav_soil.search.policy import DEFAULT_METHODS

__all__ = ["register", "run", "run_fidelity"]


def _theta(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"theta must be a number, got {text!r}") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"theta must be a finite number > 0, got {text}")
    return v


def _method(text: str) -> str:
    from uav_soil.search.policy import MethodSpec

    try:
        return MethodSpec.parse(text).name
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def register(sub: Any) -> None:
    p = sub.add_parser(
        "experiment", help="run the paper's Monte Carlo campaign",
        description="Run methods x visibilities x trials with common random numbers and write "
        "results.csv, summary.json, summary.md, config.json and PNG figures into --out.")
    p.add_argument("--trials", type=int_in(1), default=5000,
                   help="number of maps (default 5000, as the paper)")
    p.add_argument("--seed", type=_seed, default=0, help="root seed (default 0)")
    p.add_argument("--out", type=path_arg, default=Path("runs/experiment"),
                   help="output directory (default runs/experiment)")
    p.add_argument("--methods", nargs="+", type=_method, default=list(DEFAULT_METHODS),
                   metavar="METHOD",
                   help="PATTERN or KIND+PATTERN (default: the paper's four, "
                   "ours+lissajous and seek+lissajous)")
    p.add_argument("--thetas", nargs="+", type=_theta, default=list(PAPER_THETAS),
                   metavar="THETA", help="the world's visibility factors (default 0.7 0.2)")
    p.add_argument("--belief-thetas", nargs="+", type=_theta, default=[], metavar="THETA",
                   help="the policies' beliefs about theta, each run in every world theta "
                   "(default: believe the world's theta)")
    p.add_argument("--workers", type=int_in(1), default=None,
                   help="processes (default: the usable CPUs)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local processes (default) or a Ray cluster")
    p.add_argument("--address", default=None,
                   help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--batch-size", type=int_in(1), default=None,
                   help="trials per task (default: about 16 tasks per worker)")
    p.add_argument("--generator", choices=("fast", "literal"), default="fast",
                   help="soil map generator (literal = the paper's full-resolution pipeline)")
    p.add_argument("--visibility", choices=("calibrated", "paper"), default="calibrated",
                   help="visibility constants (paper = variance 0.15)")
    p.add_argument("--on-sighting", choices=("descend", "ascend"), default="descend",
                   help="height change on a sighting (Algorithm 1 literally: ascend)")
    p.add_argument("--f-means", choices=("dive", "explore"), default="dive",
                   help="the action of probability f (Eq. 4 literally: explore)")
    p.add_argument("--max-steps", type=int_in(1), default=300,
                   help="actions before truncation (default 300)")
    p.add_argument("--lissajous-ratio", choices=("3:4", "golden"), default="3:4",
                   help="Lissajous frequencies (golden = the irrational ratio near 0.8)")
    p.add_argument("--only-trial", type=int, action="append", default=[], metavar="I",
                   help="re-run only trial I (repeatable); the CSV's seed column is SEED/I")
    p.add_argument("--plain", action="store_true",
                   help="run every episode through run_episode instead of the compiled loop "
                   "(identical results, about 3x slower)")
    p.add_argument("--scheme", choices=("single", "grid"), default="single",
                   help="single: one search per map (the paper); grid: the sampling protocol, "
                   "one search per --cell-px cell of a concave field (docs/sampling.md)")
    p.add_argument("--cell-px", type=int_in(1), default=200, metavar="N",
                   help="grid cell side in map pixels with --scheme grid (default 200)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--warm", action="store_true",
                   help="only compile the episode loop into numba's cache (one time, ~20 s) "
                   "and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)

    f = sub.add_parser(
        "fidelity", help="write the paper-fidelity report from a campaign directory",
        description="Check the paper's claims C1-C7 against a campaign's results and list the "
        "ambiguities with the defaults chosen; copies the figures next to the report.")
    f.add_argument("run_dir", type=path_arg, help="a directory written by `uav-soil experiment`")
    f.add_argument("--out", type=path_arg, default=Path("docs/paper-fidelity.md"),
                   help="Markdown file to write (figures go to its folder's figures/)")
    f.set_defaults(func=run_fidelity)


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    import cv2
    import numpy

    import uav_soil

    try:  # from the metadata: importing matplotlib here would cost the command ~0.3 s
        mpl = version("matplotlib")
    except PackageNotFoundError:
        mpl = "not installed"
    return {"uav_soil": uav_soil.__version__, "python": platform.python_version(),
            "numpy": numpy.__version__, "opencv": cv2.__version__,
            "matplotlib": mpl, "platform": platform.platform()}


SMALL_RUN_EPISODES = 500
"""Below this many episodes a default run stays in this process: forking the workers and
collecting their rows costs about what sharing so little work saves (on 2 cores, 480
episodes took 0.92 s in one process and 0.95 s in two; 960 took 1.09 s and 0.84 s)."""


def _auto_workers(episodes: int) -> int:
    from uav_soil.campaign.runner import default_workers

    return 1 if episodes < SMALL_RUN_EPISODES else default_workers()


def _figure_processes(workers: int | None) -> int:
    """All figures at once on several CPUs: the system shares the CPUs out evenly, where a
    process per CPU leaves the last figure drawing alone (on 2 cores, 1,000 trials took
    2.84 s where they took 2.91)."""
    from uav_soil.campaign.figures import FIGURES
    from uav_soil.campaign.runner import default_workers

    return 1 if (workers or default_workers()) == 1 else len(FIGURES)


def run(args: argparse.Namespace) -> int:
    from uav_soil.campaign.runner import allow_fork

    allow_fork()  # before any cv2 call: local workers are then forked from this process
    from tqdm import tqdm

    from uav_soil.campaign.figure_drawer import FigureDrawer
    from uav_soil.campaign.runner import fast_available, run_campaign
    from uav_soil.campaign.summary import summarize, write_rows, write_summary

    for i in args.only_trial:
        if not 0 <= i < args.trials:
            raise ConfigError(f"--only-trial {i}: trial index {i} is outside "
                              f"0..{args.trials - 1} (--trials {args.trials})")
    cfg = CampaignConfig(
        trials=args.trials, seed=args.seed, methods=tuple(args.methods),
        thetas=tuple(args.thetas), belief_thetas=tuple(args.belief_thetas),
        generator=args.generator, visibility=args.visibility,
        on_sighting=args.on_sighting, f_means=args.f_means, max_steps=args.max_steps,
        lissajous_ratio=args.lissajous_ratio, only_trials=tuple(args.only_trial))
    if args.warm:
        from uav_soil.campaign._compile import cache_is_warm, warm_up

        if not fast_available():
            raise ConfigError("--warm: numba is not installed, nothing to compile")
        t0 = time.perf_counter()
        compiled = warm_up(sys.stderr)
        state = "compiled and cached" if compiled else "already cached"
        print(f"episode loop {state} in {time.perf_counter() - t0:.1f} s"
              + ("" if cache_is_warm() else " (numba could not write its cache: set "
                 "NUMBA_CACHE_DIR to a writable folder)"), file=sys.stderr)
        return 0
    workers = args.workers or _auto_workers(len(cfg.trial_indices) * len(cfg.method_names)
                                            * len(cfg.thetas))
    if args.backend == "ray":
        from uav_soil.campaign.runner import _import_ray

        _import_ray()  # fail before any work when Ray is missing
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create it: {exc.strerror or exc}") from exc
    meta: dict[str, Any] = {
        "config": cfg.to_json(), "workers": workers, "backend": args.backend,
        "engine": "plain" if args.plain or not fast_available() else "compiled",
        "address": args.address, "versions": _versions(),
        "command": " ".join(sys.argv), "started_utc": time.strftime(
            "%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    (out / "config.json").write_text(json.dumps(meta, indent=1) + "\n")
    if args.scheme == "grid":
        from uav_soil.campaign.sampling import run_sampling_cli

        return run_sampling_cli(cfg, args.cell_px, out, quiet=args.quiet, workers=workers)
    n_trials = len(cfg.trial_indices)
    # What is loaded so far lives until exit: out of the garbage collector's sight, the forked
    # processes' collections neither walk nor copy it, and the exit's does not walk it (numba
    # leaves enough objects for that to take a quarter of a second).
    gc.freeze()
    # The figures that need no episodes are drawn while the campaign runs, in a process that
    # imports matplotlib meanwhile; the others as soon as the rows are there, all at once
    # unless one CPU (or --workers 1) is all there is (a small run's campaign stays in this
    # process, but its figures still take a second or two of drawing to share).
    drawer = None if args.no_figures else FigureDrawer(out, cfg, processes=_figure_processes(
        args.workers) if args.backend == "local" else 1)
    with drawer or contextlib.nullcontext():
        compile_s = 0.0
        t0 = time.perf_counter()
        if not args.plain and fast_available():
            from uav_soil.campaign._compile import cache_is_warm, warm_up

            if cache_is_warm() is False:
                # compile once here, announced, rather than silently in every worker
                warm_up(None if args.quiet else sys.stderr)
                compile_s = time.perf_counter() - t0
                t0 = time.perf_counter()
            elif args.backend == "local" and workers > 1:
                warm_up()  # load the compiled loop once here; the forked workers inherit it
        gc.freeze()  # the compiled loop too, before the workers are forked
        bar = tqdm(total=n_trials, unit="trial", file=sys.stderr,
                   disable=args.quiet or not sys.stderr.isatty(), desc="experiment")
        try:
            rows = run_campaign(cfg, workers=workers, backend=args.backend, address=args.address,
                                batch_size=args.batch_size, progress=bar.update,
                                use_fast=not args.plain)
        finally:
            bar.close()
        wall = time.perf_counter() - t0
        if drawer is not None:
            drawer.start(rows)  # the figures are drawn while the tables are written
        write_rows(out / "results.csv", rows)
        summary = summarize(rows, cfg)
        summary["wall_s"] = wall
        write_summary(out, summary, cfg)
        if drawer is not None:
            drawer.wait()
    meta["wall_s"] = wall
    meta["compile_s"] = compile_s
    meta["episodes_per_s"] = len(rows) / wall if wall > 0 else None
    (out / "config.json").write_text(json.dumps(meta, indent=1) + "\n")
    if not args.quiet:
        print(f"{len(rows)} episodes ({n_trials} trials) in {wall:.1f} s "
              f"({len(rows) / max(wall, 1e-9):.0f} episodes/s, {workers} workers"
              + (f"; one-time compile {compile_s:.1f} s before" if compile_s else "")
              + f") -> {out}",
              file=sys.stderr)
    return 0


def run_fidelity(args: argparse.Namespace) -> int:
    from uav_soil.campaign.fidelity import write_fidelity

    write_fidelity(args.run_dir, args.out)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0
