"""trajectory.png: a small flight gets a zoom panel; soil and not soil in the shared colours."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np

from uav_soil._style import NOT_SOIL, SOIL
from uav_soil.mission._mission import load_mission
from uav_soil.records._plot import plot_trajectory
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


def test_a_sampling_flight_shows_its_cells_by_outcome_and_its_samples(tmp_path: Path) -> None:
    """Seen on grid-sampling: the picture had the track and the scans but not one cell, so
    which cell was sampled, and which had no soil, could not be read off it."""
    from uav_soil.frames import GeoPoint, LocalFrame
    from uav_soil.plan import sampling_plan
    from uav_soil.records._plot import CELL_OUTCOMES, SAMPLE
    from uav_soil.records._samples import SampleLog, SampleRecord

    mission = load_mission(mission_dir() / "grid-sampling.toml")
    plan = sampling_plan(mission)
    log = SampleLog(tmp_path, plan, LocalFrame(GeoPoint(47.397742, 8.545594, 488.0)),
                    world=None)
    for c, status in zip(plan.cells[:2], ("sampled", "not_found"), strict=True):
        log.add(SampleRecord(id=c.id, cell=c.label, status=status, lat=47.4, lon=8.5,
                             time_utc="2026-01-01T00:00:00.000Z", height_m=4.0,
                             soil_fraction=0.97, steps=6, in_soil=None, north_m=c.north_m,
                             east_m=c.east_m, reason="found; landed"))
    log.close()
    track = [(0.0, 0.0, 0.0), (plan.cells[0].north_m, plan.cells[0].east_m, 4.0),
             (plan.cells[1].north_m, plan.cells[1].east_m, 4.0)]
    summary = {"status": "sampled", "steps": 12, "distance_m": 300.0}

    # a map without soil: dark grey, on which the white samples show
    world = SimpleNamespace(soil=SimpleNamespace(mask=np.zeros((1000, 1000), np.uint8),
                                                 center_px=(500.0, 500.0)), res_m=0.5)

    def draw(sampling: Any) -> np.ndarray:
        path = tmp_path / "trajectory.png"
        plot_trajectory(path, mission, SimpleNamespace(rows=track), [], summary,  # type: ignore[arg-type]
                        {"world": world}, sampling=sampling)
        png = cv2.imread(str(path))
        assert png is not None
        return png

    with_cells, without = draw(log), draw(None)
    for status in ("sampled", "not_found", "not_visited"):
        colour = CELL_OUTCOMES[status][0]
        assert _share(with_cells, colour) > _share(without, colour) + 0.0008, status
    assert _share(with_cells, SAMPLE) > _share(without, SAMPLE) + 0.0001  # the samples
