"""One look for every picture uav-soil draws: the soil colours (demo.png, trajectory.png) and
the per-method markers and line styles of the campaign figures."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["FOUND", "HOME", "NOT_SOIL", "SCAN", "SOIL", "TRACK", "MethodStyle",
           "method_styles", "soil_cmap", "soil_legend_handles"]

SOIL = "#e0b878"
"""Soil: tan."""
NOT_SOIL = "#3d3d3d"
"""Not soil: dark grey."""
TRACK = "#00c8ff"
"""The flown (or simulated) track: cyan, visible on both."""
SCAN = "#ffffff"
"""Outline of a scan's footprint."""
FOUND = "#ff2d55"
"""The found point (a star with a black edge)."""
HOME = "#ffffff"
"""Home / the start point (a black-edged marker)."""

# Okabe-Ito: distinguishable with the common colour-vision deficiencies.
# Black sixth: the sixth campaign method (seek) is the one that sits on top of the others at
# 100 % success, where the pale sky blue disappeared among them.
_COLOURS = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#000000", "#56B4E9",
            "#F0E442")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
_LINES: tuple[Any, ...] = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (8, 2)),
                           (0, (1, 1)), (0, (3, 1, 1, 1)))


@dataclass(frozen=True)
class MethodStyle:
    """How one method is drawn in every campaign figure."""

    colour: str
    """Line and marker colour."""
    marker: str
    """Marker shape (distinct per method, so overlapping curves stay visible)."""
    line: Any
    """Matplotlib line style."""
    marker_size: float
    """Marker size: later methods smaller, so a marker drawn on top leaves the earlier one
    visible around it."""


def method_styles(methods: Sequence[str]) -> dict[str, MethodStyle]:
    """A distinct colour, marker and line style per method, in the order given."""
    n = len(_COLOURS)
    return {m: MethodStyle(_COLOURS[i % n], _MARKERS[i % n], _LINES[i % n],
                           max(3.5, 8.0 - 1.0 * i)) for i, m in enumerate(methods)}


def soil_cmap() -> Any:
    """A two-colour map for a soil mask (0 = not soil, 255 = soil): use vmin=0, vmax=255."""
    from matplotlib.colors import ListedColormap

    return ListedColormap([NOT_SOIL, SOIL])


def soil_legend_handles() -> list[Any]:
    """Legend entries for the two soil colours."""
    from matplotlib.patches import Patch

    return [Patch(fc=SOIL, ec="none", label="soil"),
            Patch(fc=NOT_SOIL, ec="none", label="not soil")]
