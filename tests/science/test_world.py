"""The world: maps, camera geometry, views and the visibility model."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from uav_soil.errors import ConfigError, MapError
from uav_soil.world import (
    CameraModel,
    Footprint,
    MapConfig,
    SoilMap,
    VisibilityModel,
    generate_map,
    image_to_map_offset,
    load_map_png,
    map_to_image_offset,
    render_view,
)


def test_crop_sides_follow_the_paper_preset() -> None:
    fp = Footprint()
    assert [fp.crop_px(level) for level in range(11)] == [
        25, 31, 38, 44, 50, 56, 63, 69, 75, 81, 88]
    assert fp.side_px(1) - fp.side_px(0) == pytest.approx(6.25)
    assert fp.gamma(10) == pytest.approx(88 / 25)


@pytest.mark.parametrize("generator", ["fast", "literal"])
def test_generated_map_meets_target_and_never_spawns_in_soil(generator: str) -> None:
    cfg = MapConfig(generator=generator)  # type: ignore[arg-type]
    rng = np.random.default_rng(42)
    for target in (0.06, 0.25, 0.45):
        m = generate_map(rng, config=cfg, abundance=target)
        assert m.mask.shape == (1000, 1000)
        assert set(np.unique(m.mask)) <= {0, 255}
        assert not m.is_soil(500, 500)
        # closing only adds soil, a little
        assert target - 0.01 < m.abundance < target + 0.05


def test_map_generation_is_reproducible_from_the_generator_seed() -> None:
    a = generate_map(np.random.default_rng(7))
    b = generate_map(np.random.default_rng(7))
    c = generate_map(np.random.default_rng(8))
    assert np.array_equal(a.mask, b.mask)
    assert not np.array_equal(a.mask, c.mask)


def test_map_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match="abundance"):
        MapConfig(abundance_min=0.6, abundance_max=0.5)
    with pytest.raises(ConfigError, match="generator"):
        MapConfig(generator="slow")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="abundance"):
        generate_map(np.random.default_rng(0), abundance=1.5)


def test_png_mask_round_trip(tmp_path) -> None:
    mask = np.zeros((60, 80), np.uint8)
    mask[10:30, 40:70] = 255
    path = tmp_path / "field.png"
    cv2.imwrite(str(path), mask)
    m = load_map_png(path, resolution_m_px=0.2)
    assert m.width_px == 80 and m.height_px == 60
    assert m.resolution_m_px == 0.2
    assert m.abundance == pytest.approx(600 / 4800)
    assert m.is_soil(50, 20) and not m.is_soil(5, 5) and not m.is_soil(-3, 20)
    with pytest.raises(ValueError):
        m.mask[0, 0] = 1  # read-only


def test_unreadable_maps_give_one_clear_error(tmp_path) -> None:
    with pytest.raises(MapError, match="cannot read"):
        load_map_png(tmp_path / "missing.png")
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not a png at all")
    with pytest.raises(MapError, match="not a readable image"):
        load_map_png(junk)
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((5, 5), np.uint8))
    with pytest.raises(MapError, match="at least"):
        load_map_png(tiny)
    with pytest.raises(ConfigError, match="resolution"):
        load_map_png(tiny, resolution_m_px=float("nan"))
    with pytest.raises(MapError):
        SoilMap(np.zeros((4, 4), np.float32))


def test_camera_model_matches_the_notes_example() -> None:
    cam = CameraModel(hfov_deg=60.0)
    h_min, h_max = cam.height_band(0.1)
    assert h_min == pytest.approx(2.165, abs=1e-3)
    assert h_max == pytest.approx(7.578, abs=1e-3)
    assert cam.footprint_m(h_min) == pytest.approx(2.5)
    assert cam.gsd_m_px(h_min) == pytest.approx(0.1)
    assert cam.spacing_m(10.0, overlap=0.25) == pytest.approx(0.75 * cam.footprint_m(10.0))
    assert cam.level_altitude_m(10, h_min, h_max) == pytest.approx(h_max)
    assert cam.focal_length_mm == pytest.approx(6.17 / (2 * math.tan(math.radians(30))))
    with pytest.raises(ConfigError):
        CameraModel(hfov_deg=0.0)
    with pytest.raises(ConfigError):
        cam.spacing_m(10.0, overlap=1.0)


def test_view_crops_resizes_and_treats_outside_as_not_soil() -> None:
    mask = np.zeros((200, 200), np.uint8)
    mask[90:110, 90:110] = 255
    v = render_view(mask, 100, 100, 25)
    assert v.shape == (25, 25)
    assert v[12, 12] == 255 and v[0, 0] == 0
    v = render_view(mask, 100, 100, 88)
    assert v.shape == (25, 25) and 0 < v.mean() < 255
    corner = render_view(np.full((100, 100), 255, np.uint8), 0, 0, 50)
    assert corner[:10, :10].max() == 0 and corner[-5:, -5:].min() == 255


@pytest.mark.parametrize("yaw", [0.0, 90.0, 37.0, -120.0])
def test_a_yawed_view_rotates_with_the_camera(yaw: float) -> None:
    mask = np.zeros((300, 300), np.uint8)
    mask[80:110, 170:200] = 255  # north-east of the centre (150, 150)
    v = render_view(mask, 150, 150, 150, out_px=75, yaw_deg=yaw)
    rows, cols = np.nonzero(v > 127)
    du, dv = cols.mean() - 37, rows.mean() - 37
    dx, dy = image_to_map_offset(du * 2, dv * 2, yaw)
    assert dx == pytest.approx(35, abs=4) and dy == pytest.approx(-55, abs=4)


def test_offsets_round_trip() -> None:
    for yaw in (0.0, 45.0, 200.0):
        assert map_to_image_offset(*image_to_map_offset(3.0, -4.0, yaw), yaw) == pytest.approx(
            (3.0, -4.0))
    assert image_to_map_offset(1.0, 0.0, 90.0) == pytest.approx((0.0, 1.0))  # right is south


def test_calibrated_visibility_reproduces_the_fig5_caption() -> None:
    rng = np.random.default_rng(3)
    low, high = VisibilityModel(theta=0.2), VisibilityModel(theta=0.7)
    fn_low_4, fp_low_4 = low.error_rates(4, rng, trials=300)
    assert fn_low_4 > 0.9  # nearly all soil missed above zh = 0.4
    assert 0.01 <= fp_low_4 <= 0.02
    for level in range(11):
        fn, fp = high.error_rates(level, rng, trials=200)
        assert fn < 0.15, level  # little soil missed in high visibility
        assert 0.01 <= fp <= 0.02
    # theta has no effect at zh = 0
    assert low.error_rates(0, np.random.default_rng(1), trials=100) == high.error_rates(
        0, np.random.default_rng(1), trials=100)


def test_paper_literal_visibility_breaks_the_caption_as_the_notes_say() -> None:
    paper = VisibilityModel.preset("paper", 0.7)
    assert paper.nu_sd == pytest.approx(math.sqrt(0.15))
    fns = [paper.error_rates(level, np.random.default_rng(level), trials=300)[0]
           for level in (0, 5, 10)]
    assert all(fn > 0.15 for fn in fns)


def test_visibility_rejects_nonsense() -> None:
    with pytest.raises(ConfigError, match="theta"):
        VisibilityModel(theta=0.0)
    with pytest.raises(ConfigError, match="theta"):
        VisibilityModel(theta=float("nan"))
    with pytest.raises(ConfigError, match="preset"):
        VisibilityModel.preset("foggy", 0.5)  # type: ignore[arg-type]
