"""Image sources: the colour segmenter (default and calibrated) on the simulator's RGB
camera, the OpenCV source over a frame glob with the telemetry pose, and a whole flight with
colour images over the MAVLink camera protocol."""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from sim_vehicle.world import World, WorldConfig
from tests.agent.conftest import MISSIONS, run_fly
from uav_soil.agent import ColourSegmenter, OpenCvCamera
from uav_soil.errors import ConfigError
from uav_soil.world import render_view


def _views(alt: float, n: float, e: float) -> tuple[np.ndarray, np.ndarray]:
    w = World(WorldConfig(seed=3, image_mode="rgb"))
    rgb = w.render(n, e, alt, 0.0, np.random.default_rng(0))
    x, y = w.ned_to_px(n, e)
    truth = render_view(w.soil.mask, x, y, w.crop_px_for_altitude(alt), out_px=rgb.shape[0])
    return rgb, truth > 127


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.logical_and(a, b).sum()) / max(1, int(np.logical_or(a, b).sum()))


def _edge_views(alt: float) -> tuple[np.ndarray, np.ndarray]:
    """Views on the edge of a soil blob (both classes in view)."""
    for n in np.arange(2.0, 10.0, 0.5):
        for e in np.arange(24.0, 32.0, 0.5):
            rgb, truth = _views(alt, float(n), float(e))
            if 0.3 < truth.mean() < 0.7:
                return rgb, truth
    raise AssertionError("no blob edge found")


@pytest.mark.parametrize("alt", [2.2, 4.9, 7.5])
def test_default_segmenter_finds_the_simulated_soil(alt: float) -> None:
    rgb, truth = _edge_views(alt)
    mask = ColourSegmenter().segment(rgb) > 0
    assert _iou(mask, truth) > 0.95


def test_calibration_fits_the_soil_colour() -> None:
    rgb, truth = _edge_views(4.9)
    seg = ColourSegmenter.calibrate(rgb, truth.astype(np.uint8) * 255)
    assert _iou(seg.segment(rgb) > 0, truth) > 0.9
    assert seg.h_max < 35  # brown, not the green of the vegetation
    with pytest.raises(ConfigError):
        ColourSegmenter.calibrate(rgb, np.zeros(truth.shape, np.uint8))


def test_opencv_source_reads_frames_with_the_telemetry_pose(tmp_path: Path) -> None:
    rgb, truth = _views(2.2, 6.0, 28.5)
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"f{i:02d}.png"), rgb)
    tel = SimpleNamespace(north_m=6.0, east_m=28.5, height_m=2.2, yaw_deg=90.0,
                          time_boot_ms=12_000)

    async def guard() -> None:
        return None

    vehicle = SimpleNamespace(tel=tel, guard=guard)
    cam = OpenCvCamera(vehicle, str(tmp_path / "*.png"))  # type: ignore[arg-type]
    caps = [asyncio.run(cam.capture()) for _ in range(4)]  # wraps round the 3 files
    c = caps[-1]
    assert (c.north_m, c.east_m, c.height_m, c.yaw_deg) == (6.0, 28.5, 2.2, 90.0)
    assert c.time_s == 12.0 and c.index == 3
    assert _iou(c.image > 0, truth) > 0.95
    with pytest.raises(ConfigError, match="no files"):
        OpenCvCamera(vehicle, str(tmp_path / "none-*.png"))  # type: ignore[arg-type]


def test_a_flight_with_colour_images_over_the_camera_protocol(tmp_path: Path) -> None:
    mission = tmp_path / "rgb.toml"
    mission.write_text((MISSIONS / "paper-high-visibility.toml").read_text().replace(
        "speedup = 20.0", "speedup = 20.0\nimage_mode = \"rgb\""))
    out = tmp_path / "run"
    r = run_fly("--sim", "--seed", "6", "--mission", str(mission), "--out", str(out),
                "--speedup", "25")
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["sim"]["found_in_soil"] is True and not math.isnan(s["found"]["north_m"])
