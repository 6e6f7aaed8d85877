"""The world the simulator flies over: a soil map placed on the Earth around home.

Coordinate convention (every other module relies on it):

* Map pixels are ``(x_px, y_px) = (col, row)``: x grows east, y grows south, as in
  :mod:`uav_soil.world`.
* Home is the map's centre pixel ``(cx, cy) = (width // 2, height // 2)`` (the paper's start),
  unless a take-off point is given: the vehicle then boots there (its HOME_POSITION and the
  origin of its LOCAL_POSITION_NED, as a real EKF's), and the map stays where it is.
* World NED metres around the map centre (``home`` below): ``north_m = -(y_px - cy) * res`` and
  ``east_m = (x_px - cx) * res``; ``down_m = 0`` is the ground (a flat field at home altitude).
* Geodetic: local NED <-> WGS-84 with :func:`pymap3d.ned2geodetic` / :func:`pymap3d.geodetic2ned`
  about home (lat, lon, alt AMSL); MAVLink carries lat/lon in degE7 and altitudes in mm.

The camera sees the map through the science core (:func:`uav_soil.world.render_view` and
:class:`uav_soil.world.VisibilityModel`): no second implementation of the geometry here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import pymap3d

from sim_vehicle.errors import ConfigError, WorldError
from uav_soil.errors import UavSoilError
from uav_soil.world import (
    CameraModel,
    Footprint,
    MapConfig,
    SoilMap,
    VisibilityModel,
    generate_map,
    load_map_png,
    render_view,
)
from uav_soil.world.camera import crop_side_px

__all__ = ["ImageMode", "World", "WorldConfig", "level_for_altitude"]

ImageMode = Literal["gray", "rgb"]

# PX4 SITL's default home (Zurich), so logs look familiar.
_DEFAULT_HOME = (47.397742, 8.545594, 488.0)


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


@dataclass(frozen=True, kw_only=True)
class WorldConfig:
    """Where the soil is and how the camera sees it."""

    seed: int = 0
    """Seed of the map generator and of the camera's noise (numpy Generators, no global RNG)."""
    abundance: float | None = None
    """Target soil fraction of a generated map; None draws it from U(0.05, 0.50)."""
    map_path: str | None = None
    """A soil mask PNG (>= 128 is soil) instead of a generated map."""
    map_size_px: int = 1000
    """Side of a generated map, pixels."""
    resolution_m_px: float = 0.1
    """Ground size of one map pixel, metres."""
    visibility_theta: float = 0.7
    """Visibility factor theta of Eq. 8 (0.7 high, 0.2 low)."""
    hfov_deg: float = 60.0
    """Horizontal (= vertical, square image) field of view of the nadir camera, degrees."""
    home_lat_deg: float = _DEFAULT_HOME[0]
    """Home latitude, degrees (the map centre)."""
    home_lon_deg: float = _DEFAULT_HOME[1]
    """Home longitude, degrees."""
    home_alt_m: float = _DEFAULT_HOME[2]
    """Home (ground) altitude above mean sea level, metres."""
    takeoff_lat_deg: float | None = None
    """Where the vehicle stands at boot (its home and EKF origin), latitude in degrees; None
    = the map centre. A field is flown from wherever the truck stopped, not from its centre."""
    takeoff_lon_deg: float | None = None
    """Longitude of the take-off point, degrees (given with ``takeoff_lat_deg``)."""
    fence_margin_m: float = 10.0
    """The horizontal geofence is the map's extent plus this margin on every side, metres."""
    image_mode: ImageMode = "gray"
    """``gray``: the observed binary (0/255) at the policy's 25 px; ``rgb``: a textured colour
    image of ``rgb_px`` pixels for a real-camera segmenter."""
    rgb_px: int = 200
    """Side of the RGB image, pixels."""

    def __post_init__(self) -> None:
        if self.abundance is not None and not (
                math.isfinite(self.abundance) and 0.0 < self.abundance < 1.0):
            raise ConfigError(f"abundance must be in (0, 1), got {self.abundance}")
        if not 32 <= self.map_size_px <= 20000:
            raise ConfigError(f"map_size_px must be in [32, 20000], got {self.map_size_px}")
        if not (_finite(self.resolution_m_px) and 0.001 <= self.resolution_m_px <= 100.0):
            raise ConfigError(f"resolution must be in [0.001, 100] m/px, got "
                              f"{self.resolution_m_px}")
        if not (_finite(self.visibility_theta) and self.visibility_theta > 0):
            raise ConfigError(f"visibility theta must be > 0, got {self.visibility_theta}")
        if not (_finite(self.hfov_deg) and 1.0 <= self.hfov_deg <= 170.0):
            raise ConfigError(f"hfov must be in [1, 170] degrees, got {self.hfov_deg}")
        if not (_finite(self.home_lat_deg) and -85.0 <= self.home_lat_deg <= 85.0):
            raise ConfigError(f"home latitude must be in [-85, 85], got {self.home_lat_deg}")
        if not (_finite(self.home_lon_deg) and -180.0 <= self.home_lon_deg <= 180.0):
            raise ConfigError(f"home longitude must be in [-180, 180], got {self.home_lon_deg}")
        if not (_finite(self.home_alt_m) and -500.0 <= self.home_alt_m <= 9000.0):
            raise ConfigError(f"home altitude must be in [-500, 9000] m, got {self.home_alt_m}")
        if not (_finite(self.fence_margin_m) and self.fence_margin_m >= 0):
            raise ConfigError(f"fence margin must be >= 0 m, got {self.fence_margin_m}")
        if self.image_mode not in ("gray", "rgb"):
            raise ConfigError(f"image mode must be 'gray' or 'rgb', got {self.image_mode!r}")
        if (self.takeoff_lat_deg is None) != (self.takeoff_lon_deg is None):
            raise ConfigError("a take-off point needs both latitude and longitude")
        if self.takeoff_lat_deg is not None and not (
                _finite(self.takeoff_lat_deg, self.takeoff_lon_deg or 0.0)
                and -85.0 <= self.takeoff_lat_deg <= 85.0
                and -180.0 <= (self.takeoff_lon_deg or 0.0) <= 180.0):
            raise ConfigError(f"take-off point must be a latitude in [-85, 85] and a longitude "
                              f"in [-180, 180], got {self.takeoff_lat_deg}, "
                              f"{self.takeoff_lon_deg}")
        if not 16 <= self.rgb_px <= 2000:
            raise ConfigError(f"rgb_px must be in [16, 2000], got {self.rgb_px}")


def level_for_altitude(camera: CameraModel, alt_m: float, resolution_m_px: float,
                       footprint: Footprint | None = None) -> int:
    """The paper's height level 0..10 implied by a height above ground: the level whose
    footprint side ``25 (1 + 2.5 zh)`` px matches the camera's footprint at that height."""
    fp = footprint or Footprint()
    if not math.isfinite(alt_m):
        return 10
    side_px = camera.footprint_m(max(alt_m, 0.0)) / resolution_m_px
    zh = (side_px / fp.base_px - 1.0) / fp.zoom_per_zh if fp.zoom_per_zh > 0 else 0.0
    return int(min(10, max(0, round(10.0 * zh))))


class World:
    """A soil map on the Earth, with the camera and visibility models of the science core."""

    def __init__(self, config: WorldConfig) -> None:
        self.config = config
        rng = np.random.default_rng(config.seed)
        try:
            if config.map_path is not None:
                base = load_map_png(Path(config.map_path), config.resolution_m_px)
            else:
                generated = generate_map(rng, config=MapConfig(size_px=config.map_size_px),
                                         abundance=config.abundance)
                base = generated
            self.soil = SoilMap(base.mask, config.resolution_m_px, base.target_abundance,
                                base.draws)
            self.camera = CameraModel(hfov_deg=config.hfov_deg)
            self.visibility = VisibilityModel(theta=config.visibility_theta)
        except UavSoilError as exc:
            raise WorldError(str(exc)) from exc
        self.footprint = Footprint()
        self.res_m_px = config.resolution_m_px
        cx, cy = self.soil.center_px
        self.center_px = (cx, cy)
        self.home = (config.home_lat_deg, config.home_lon_deg, config.home_alt_m)
        self.h_min_m, self.h_max_m = self.camera.height_band(self.res_m_px, self.footprint)
        # Map extent in NED (pixel centres of the edge pixels).
        self.north_min_m = -(self.soil.height_px - 1 - cy) * self.res_m_px
        self.north_max_m = cy * self.res_m_px
        self.east_min_m = -cx * self.res_m_px
        self.east_max_m = (self.soil.width_px - 1 - cx) * self.res_m_px
        m = config.fence_margin_m
        self.fence_ne_m = (self.north_min_m - m, self.north_max_m + m,
                           self.east_min_m - m, self.east_max_m + m)
        # A fixed rock layer for the RGB texture, drawn once from its own seeded stream.
        self._rgb_rng_seed = int(rng.integers(0, 2**31 - 1))
        self._rocks: np.ndarray | None = None
        nan3 = (math.nan, math.nan, math.nan)
        self._geo_cache: tuple[tuple[float, float, float], tuple[float, float, float]] = (
            nan3, nan3)
        self.takeoff_ne_m = self._takeoff_ne_m()
        """Where the vehicle boots, metres from the map centre (its home and EKF origin)."""

    def _takeoff_ne_m(self) -> tuple[float, float]:
        c = self.config
        if c.takeoff_lat_deg is None or c.takeoff_lon_deg is None:
            return (0.0, 0.0)
        n, e, _ = self.geodetic_to_ned(c.takeoff_lat_deg, c.takeoff_lon_deg, self.home[2])
        n0, n1, e0, e1 = self.fence_ne_m
        if not (n0 < n < n1 and e0 < e < e1):
            raise WorldError(
                f"take-off point {c.takeoff_lat_deg:.7f}, {c.takeoff_lon_deg:.7f} is "
                f"{math.hypot(n, e):.0f} m from the map centre, outside the simulated world "
                f"(N {n0:+.0f} … {n1:+.0f} m, E {e0:+.0f} … {e1:+.0f} m with its fence margin)")
        return (n, e)

    # --- coordinates -------------------------------------------------------------------------

    def rehome(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        """Anchor the map centre at another geodetic home (the follower camera takes it from
        the autopilot's HOME_POSITION)."""
        if not (_finite(lat_deg, lon_deg, alt_amsl_m) and abs(lat_deg) <= 85.0
                and abs(lon_deg) <= 180.0 and -500.0 <= alt_amsl_m <= 9000.0):
            raise WorldError(f"unusable home {lat_deg}, {lon_deg}, {alt_amsl_m}")
        self.home = (lat_deg, lon_deg, alt_amsl_m)

    def ned_to_px(self, north_m: float, east_m: float) -> tuple[float, float]:
        cx, cy = self.center_px
        return cx + east_m / self.res_m_px, cy - north_m / self.res_m_px

    def px_to_ned(self, x_px: float, y_px: float) -> tuple[float, float]:
        cx, cy = self.center_px
        return -(y_px - cy) * self.res_m_px, (x_px - cx) * self.res_m_px

    def ned_to_geodetic(self, north_m: float, east_m: float, down_m: float
                        ) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a local NED point."""
        key = (north_m, east_m, down_m)
        if key == self._geo_cache[0]:
            return self._geo_cache[1]  # several telemetry messages per tick share one pose
        lat, lon, alt = pymap3d.ned2geodetic(north_m, east_m, down_m, *self.home)
        out = (float(lat), float(lon), float(alt))
        self._geo_cache = (key, out)
        return out

    def geodetic_to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float
                        ) -> tuple[float, float, float]:
        """Local NED (north, east, down) metres of a geodetic point."""
        n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_amsl_m, *self.home)
        return float(n), float(e), float(d)

    def inside_fence(self, north_m: float, east_m: float, down_m: float,
                     max_height_m: float) -> bool:
        """Whether a point lies inside the horizontal fence box and below the height limit."""
        if not _finite(north_m, east_m, down_m):
            return False
        n0, n1, e0, e1 = self.fence_ne_m
        return n0 <= north_m <= n1 and e0 <= east_m <= e1 and -down_m <= max_height_m

    # --- camera --------------------------------------------------------------------------------

    def level_for_altitude(self, alt_m: float) -> int:
        return level_for_altitude(self.camera, alt_m, self.res_m_px, self.footprint)

    def crop_px_for_altitude(self, alt_m: float) -> int:
        """Side in map pixels of the ground square the camera sees from ``alt_m``."""
        side = self.camera.footprint_m(max(alt_m, 0.0)) / self.res_m_px
        # Round half up as the paper's crop sides, with the policy's own rounding (and slack).
        crop = crop_side_px(side)
        return int(min(max(crop, 1), 4 * max(self.soil.width_px, self.soil.height_px)))

    def render(self, north_m: float, east_m: float, alt_m: float, yaw_deg: float,
               rng: np.random.Generator, mode: ImageMode | None = None) -> np.ndarray:
        """The camera image at a pose: ``gray`` is the observed binary at 25 px (0/255, the
        visibility model applied at the level implied by the height); ``rgb`` is an
        (rgb_px, rgb_px, 3) BGR uint8 colour image of the same ground square."""
        mode = mode or self.config.image_mode
        if not _finite(north_m, east_m, alt_m, yaw_deg):
            raise ConfigError("camera pose must be finite")
        x, y = self.ned_to_px(north_m, east_m)
        crop = self.crop_px_for_altitude(alt_m)
        level = self.level_for_altitude(alt_m)
        if mode == "gray":
            view = render_view(self.soil.mask, x, y, crop, out_px=self.footprint.image_px,
                               yaw_deg=yaw_deg)
            seen = self.visibility.observe(view, level, rng)
            return np.where(seen, np.uint8(255), np.uint8(0))
        return self._render_rgb(x, y, crop, level, yaw_deg, rng)

    def _render_rgb(self, x: float, y: float, crop: int, level: int, yaw_deg: float,
                    rng: np.random.Generator) -> np.ndarray:
        out = self.config.rgb_px
        soil = render_view(self.soil.mask, x, y, crop, out_px=out, yaw_deg=yaw_deg)
        if self._rocks is None:
            r = np.random.default_rng(self._rgb_rng_seed)
            speck = (r.random(self.soil.mask.shape, dtype=np.float32) < 0.004).astype(np.uint8)
            self._rocks = cv2.dilate(speck * 255, np.ones((3, 3), np.uint8))
        rocks = render_view(self._rocks, x, y, crop, out_px=out, yaw_deg=yaw_deg)
        w_soil = (soil.astype(np.float32) / 255.0)[..., None]
        w_rock = (rocks.astype(np.float32) / 255.0)[..., None] * (1.0 - w_soil)
        grass = np.array([50, 140, 60], np.float32)   # BGR green
        earth = np.array([55, 85, 125], np.float32)   # BGR brown
        stone = np.array([150, 150, 150], np.float32)  # grey
        img = grass * (1.0 - w_soil - w_rock) + earth * w_soil + stone * w_rock
        # Haze grows with height like the visibility model's alpha (0 at zh = 0).
        haze = float(np.clip(self.visibility.base_alpha(level) - 0.5, 0.0, 0.9))
        img = img * (1.0 - haze) + 200.0 * haze
        img += rng.normal(0.0, 6.0, img.shape).astype(np.float32)
        return np.clip(img, 0, 255).astype(np.uint8)

    def encode_png(self, image: np.ndarray) -> bytes:
        ok, buf = cv2.imencode(".png", image)
        if not ok:  # pragma: no cover - cv2 fails only on bad arrays, which render never makes
            raise WorldError("PNG encoding failed")
        return bytes(buf)
