"""argparse value types shared by the command lines (``uav-soil …`` and ``sim-vehicle``).

Each raises :class:`argparse.ArgumentTypeError`, so argparse reports ``argument --flag: …``
in one line and exits 2.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

__all__ = ["DEFAULT_SEED", "SPEEDUP_MAX", "SPEEDUP_MIN", "finite_float", "float_in", "int_in",
           "nonempty", "path_arg", "seed"]

DEFAULT_SEED = 1
"""The world seed when none is given, the same for ``uav-soil fly --sim``, ``uav-soil demo``
and ``sim-vehicle``; one seed draws one soil map in all three (``numpy.random.default_rng(seed)``
into :func:`uav_soil.world.generate_map`, as :class:`sim_vehicle.world.World` does)."""
SPEEDUP_MIN, SPEEDUP_MAX = 0.05, 1000.0
"""Simulation speed-up bounds of ``fly --speedup`` and ``sim-vehicle --speedup``, one cap for
both. At 1000x the 50 Hz physics needs 50,000 steps per wall second; an idle simulator on the
reference 2-core machine already reaches only ~925x there (its stopped line's
``speed_factor``), so a larger factor would be a number the clock does not keep."""


def finite_float(text: str) -> float:
    """A finite float (no NaN, no infinity)."""
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite: {text!r}")
    return v


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (what numpy's ``default_rng`` accepts)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {v}")
    return v


def int_in(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """An integer in [lo, hi], or >= lo without ``hi``."""
    span = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {text!r}"
                                             ) from None
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"must be {span}, got {v}")
        return v
    return parse


def float_in(lo: float, hi: float, *, hi_open: bool = False) -> Callable[[str], float]:
    """A finite float in [lo, hi] (or [lo, hi) with ``hi_open``)."""
    def parse(text: str) -> float:
        v = finite_float(text)
        if not (lo <= v < hi if hi_open else lo <= v <= hi):
            raise argparse.ArgumentTypeError(
                f"must be in [{lo:g}, {hi:g}{')' if hi_open else ']'}, got {v:g}")
        return v
    return parse


def nonempty(text: str) -> str:
    """A file or directory name that is not empty (``''`` would silently mean ``.``)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty")
    return text


def path_arg(text: str) -> Path:
    """A non-empty path."""
    return Path(nonempty(text))
