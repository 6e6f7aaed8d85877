"""trajectory.png: a small flight gets a zoom panel; soil and not soil in the shared colours."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np

from uav_soil._style import NOT_SOIL, SOIL
from uav_soil.agent._mission import load_mission
from uav_soil.agent._plot import plot_trajectory
from uav_soil.shipped import mission_dir


def _share(png: np.ndarray, hex_rgb: str) -> float:
    r, g, b = (int(hex_rgb[i:i + 2], 16) for i in (1, 3, 5))
    return float((np.abs(png.astype(int) - np.array([b, g, r])).sum(axis=2) <= 12).mean())


def _plot(tmp_path: Path, track: list[tuple[float, float, float]]) -> np.ndarray:
    mission = load_mission(mission_dir() / "paper-high-visibility.toml")
    mask = np.zeros((1000, 1000), np.uint8)
    mask[:, :480] = 255  # soil west of home
    world = SimpleNamespace(soil=SimpleNamespace(mask=mask, center_px=(500.0, 500.0)),
                            res_m=0.1)
    captures: list[dict[str, Any]] = [
        {"north_m": n, "east_m": e, "height_m": 3.0, "yaw_deg": 0.0} for n, e, _ in track]
    summary = {"status": "found", "steps": len(track), "distance_m": 4.0,
               "found": {"north_m": track[-1][0], "east_m": track[-1][1]}}
    path = tmp_path / "trajectory.png"
    plot_trajectory(path, mission, SimpleNamespace(rows=track), captures, summary,  # type: ignore[arg-type]
                    {"world": world})
    png = cv2.imread(str(path))
    assert png is not None
    return png


def test_a_short_flight_gets_a_zoom_panel_with_the_soil_colours(tmp_path: Path) -> None:
    png = _plot(tmp_path, [(0.0, 0.0, 4.0), (1.0, -1.0, 3.0), (1.9, -1.6, 2.2)])
    h, w, _ = png.shape
    assert w > 1.5 * h  # two panels: the whole area and the flown region
    assert _share(png, SOIL) > 0.05 and _share(png, NOT_SOIL) > 0.05


def test_a_flight_across_the_area_has_one_panel(tmp_path: Path) -> None:
    png = _plot(tmp_path, [(0.0, 0.0, 4.0), (40.0, -40.0, 3.0), (-40.0, 40.0, 2.2)])
    h, w, _ = png.shape
    assert w < 1.2 * h
