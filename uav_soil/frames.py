"""The frame conventions, end to end: image pixels ↔ map (world px) ↔ local NED ↔ WGS84.

One convention for everything that flies (docs/flying.md draws it):

* **Image** (the 25 × 25 policy image): ``u`` to the right, ``v`` down, origin top-left; the
  image centre is ``((n - 1) / 2, (n - 1) / 2)``. The camera is nadir and the **image top points
  along the vehicle's heading** ``yaw`` (degrees, clockwise from north, the NED heading).
* **Map / world pixels**: ``x`` east, ``y`` south (image rows of a north-up map), the axes of
  :mod:`uav_soil.world` and :mod:`uav_soil.search`. An image offset becomes a map offset with
  :func:`uav_soil.world.image_to_map_offset` (a rotation by the capture's yaw).
* **Local NED** (metres, relative to home): ``north = -(y - cy) * res``, ``east = (x - cx) * res``
  where ``(cx, cy)`` is the pixel under home and ``res`` the pixel size in metres. In flight the
  agent uses *virtual* pixels of ``res = footprint_m(h_min) / image_px`` with home at pixel
  (0, 0), so the policy runs exactly as on the paper's maps. ``down`` is minus the height above
  home; the ground is assumed flat at home's altitude (height above ground = -down).
* **WGS84**: geodetic latitude/longitude in degrees and altitude in metres (AMSL as MAVLink
  reports it), converted to and from NED around home with :mod:`pymap3d` (``ned2geodetic`` /
  ``geodetic2ned``), never with flat-earth approximations.

The simulator (sim_vehicle) uses the same convention with home at the centre pixel of its map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pymap3d

from uav_soil.errors import ConfigError
from uav_soil.world.view import image_to_map_offset

__all__ = [
    "GeoPoint",
    "LocalFrame",
    "PixelGrid",
    "image_offset_to_ned",
    "quaternion_to_yaw_deg",
    "wrap_yaw_deg",
]


def wrap_yaw_deg(yaw_deg: float) -> float:
    """A heading in [0, 360)."""
    return yaw_deg % 360.0


def quaternion_to_yaw_deg(q: tuple[float, float, float, float] | list[float]) -> float:
    """Heading (clockwise from north, degrees in [0, 360)) of a MAVLink attitude quaternion
    ``(w, x, y, z)`` (body FRD relative to NED, as CAMERA_IMAGE_CAPTURED.q). A null or
    non-finite quaternion gives NaN (the caller must decide what to do with it)."""
    w, x, y, z = (float(c) for c in q)
    if not all(math.isfinite(c) for c in (w, x, y, z)) or (w * w + x * x + y * y + z * z) < 1e-9:
        return math.nan
    yaw = math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
    return wrap_yaw_deg(yaw)


@dataclass(frozen=True, slots=True)
class GeoPoint:
    """A WGS84 position."""

    lat_deg: float
    """Geodetic latitude, degrees."""
    lon_deg: float
    """Longitude, degrees."""
    alt_m: float
    """Altitude, metres (AMSL as MAVLink reports it; the ellipsoid/geoid difference is ignored
    because both ends of every conversion use the same altitude reference)."""


@dataclass(frozen=True, slots=True)
class LocalFrame:
    """Local NED around a home position, converted with pymap3d (WGS84 ellipsoid)."""

    home: GeoPoint
    """Origin of the frame."""

    def __post_init__(self) -> None:
        h = self.home
        if not (math.isfinite(h.lat_deg) and -90.0 <= h.lat_deg <= 90.0):
            raise ConfigError(f"home latitude must be in [-90, 90], got {h.lat_deg}")
        if not (math.isfinite(h.lon_deg) and -180.0 <= h.lon_deg <= 180.0):
            raise ConfigError(f"home longitude must be in [-180, 180], got {h.lon_deg}")
        if not math.isfinite(h.alt_m):
            raise ConfigError(f"home altitude must be finite, got {h.alt_m}")

    def to_geodetic(self, north_m: float, east_m: float, down_m: float = 0.0) -> GeoPoint:
        lat, lon, alt = pymap3d.ned2geodetic(north_m, east_m, down_m, self.home.lat_deg,
                                             self.home.lon_deg, self.home.alt_m)
        return GeoPoint(float(lat), float(lon), float(alt))

    def to_ned(self, point: GeoPoint) -> tuple[float, float, float]:
        n, e, d = pymap3d.geodetic2ned(point.lat_deg, point.lon_deg, point.alt_m,
                                       self.home.lat_deg, self.home.lon_deg, self.home.alt_m)
        return float(n), float(e), float(d)


@dataclass(frozen=True, slots=True)
class PixelGrid:
    """World pixels (x east, y south) ↔ local north/east metres.

    ``cx, cy`` is the pixel under home, ``res_m`` the pixel side in metres.
    """

    res_m: float
    """Side of one pixel, metres."""
    cx: float = 0.0
    """x of the pixel under home."""
    cy: float = 0.0
    """y of the pixel under home."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.res_m) and self.res_m > 0):
            raise ConfigError(f"pixel size must be a positive number of metres, got {self.res_m}")

    def to_ne(self, x_px: float, y_px: float) -> tuple[float, float]:
        """(north_m, east_m) of a pixel position."""
        return -(y_px - self.cy) * self.res_m, (x_px - self.cx) * self.res_m

    def to_px(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(x_px, y_px) of a north/east position."""
        return self.cx + east_m / self.res_m, self.cy - north_m / self.res_m


def image_offset_to_ned(du_px: float, dv_px: float, yaw_deg: float, gsd_m: float
                        ) -> tuple[float, float]:
    """An offset in image pixels (u right, v down) of a nadir image taken at heading
    ``yaw_deg`` with ground sample distance ``gsd_m`` as (d_north_m, d_east_m)."""
    dx, dy = image_to_map_offset(du_px, dv_px, yaw_deg)
    return -dy * gsd_m, dx * gsd_m
