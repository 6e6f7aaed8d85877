"""The camera footprint model, in map pixels (the paper) and in metres (a real camera).

Height is a normalised level ``zh`` in {0, 0.1, ..., 1}, kept as an integer ``level`` 0..10 so
that ``zh < 0.1`` is exact. The footprint side grows linearly with height, as for a pinhole
camera: ``side(zh) = base * (1 + 2.5 * zh)`` (1x at zh = 0, 2x at 0.4, 3.5x at 1), so
``h_max = 3.5 * h_min``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from uav_soil.errors import ConfigError

__all__ = ["CROP_SLACK_PX", "LEVELS", "CameraModel", "Footprint", "crop_side_px", "level_to_zh",
           "zh_to_level"]

LEVELS = 10
"""The highest height level; ``zh = level / LEVELS``."""


def level_to_zh(level: int) -> float:
    return level / LEVELS


def zh_to_level(zh: float) -> int:
    if not 0.0 <= zh <= 1.0:
        raise ConfigError(f"normalised height must be in [0, 1], got {zh}")
    return int(round(zh * LEVELS))


CROP_SLACK_PX = 1e-9
"""A side this little under a half pixel still rounds up. The paper's sides at levels 2, 6 and
10 are exactly 37.5, 62.5 and 87.5 px; computed from metres (a flight's h_max / h_min, the
simulated camera's height) they land a few ulps either side, and the policy and the camera
must cut the same crop."""


def crop_side_px(side_px: float) -> int:
    """A crop side in whole pixels: round half up (with :data:`CROP_SLACK_PX`), as the
    paper's; the policy's footprint and sim_vehicle's camera both round with it."""
    return int(math.floor(side_px + 0.5 + CROP_SLACK_PX))


@dataclass(frozen=True, kw_only=True)
class Footprint:
    """The paper's footprint geometry in map pixels."""

    base_px: float = 25.0
    """Side of the ground square seen at zh = 0, pixels."""
    zoom_per_zh: float = 2.5
    """Growth of the side per unit of zh: side = base * (1 + zoom_per_zh * zh)."""
    image_px: int = 25
    """Side of the (resized) image the policy sees."""

    def __post_init__(self) -> None:
        if not self.base_px > 0:
            raise ConfigError(f"base_px must be > 0, got {self.base_px}")
        if not self.zoom_per_zh >= 0:
            raise ConfigError(f"zoom_per_zh must be >= 0, got {self.zoom_per_zh}")
        if self.image_px < 3:
            raise ConfigError(f"image_px must be >= 3, got {self.image_px}")

    def side_px(self, level: int) -> float:
        """Exact footprint side at a level, pixels (one level = 6.25 px by default)."""
        return self.base_px * (1.0 + self.zoom_per_zh * level_to_zh(level))

    def crop_px(self, level: int) -> int:
        """Side of the map crop at a level: round-half-up of :meth:`side_px`."""
        return crop_side_px(self.side_px(level))

    def gamma(self, level: int) -> float:
        """Map pixels per image pixel at a level (the paper's gamma = crop side / 25)."""
        return self.crop_px(level) / self.image_px

    @property
    def h_ratio(self) -> float:
        """h_max / h_min for a pinhole camera (3.5 by default)."""
        return 1.0 + self.zoom_per_zh


@dataclass(frozen=True, kw_only=True)
class CameraModel:
    """A real nadir camera, as QGroundControl's CameraCalc sees it."""

    hfov_deg: float = 60.0
    """Horizontal field of view, degrees. The image is square, so also the vertical one."""
    image_px: int = 25
    """Side of the image the policy sees, pixels."""
    sensor_width_mm: float = 6.17
    """Sensor width, used only to express the FOV as a focal length (CAMERA_INFORMATION)."""

    def __post_init__(self) -> None:
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise ConfigError(f"hfov_deg must be in [1, 170], got {self.hfov_deg}")
        if self.image_px < 3:
            raise ConfigError(f"image_px must be >= 3, got {self.image_px}")
        if not self.sensor_width_mm > 0:
            raise ConfigError(f"sensor_width_mm must be > 0, got {self.sensor_width_mm}")

    @property
    def focal_length_mm(self) -> float:
        return self.sensor_width_mm / (2.0 * math.tan(math.radians(self.hfov_deg) / 2.0))

    def footprint_m(self, alt_m: float) -> float:
        """Side of the ground square seen from a height above ground, metres."""
        return 2.0 * alt_m * math.tan(math.radians(self.hfov_deg) / 2.0)

    def altitude_for_footprint(self, side_m: float) -> float:
        """Height above ground at which the footprint side is ``side_m``."""
        return side_m / (2.0 * math.tan(math.radians(self.hfov_deg) / 2.0))

    def gsd_m_px(self, alt_m: float) -> float:
        """Ground sample distance of the policy image, metres per image pixel."""
        return self.footprint_m(alt_m) / self.image_px

    def spacing_m(self, alt_m: float, overlap: float = 0.0) -> float:
        """Distance between scans for a given overlap fraction (0 = edge to edge)."""
        if not 0.0 <= overlap < 1.0:
            raise ConfigError(f"overlap must be in [0, 1), got {overlap}")
        return self.footprint_m(alt_m) * (1.0 - overlap)

    def height_band(self, resolution_m_px: float, footprint: Footprint | None = None
                    ) -> tuple[float, float]:
        """(h_min, h_max) in metres that reproduce the paper's geometry on a map of the given
        resolution: 0.1 m/px at 60° gives (2.17, 7.58)."""
        fp = footprint or Footprint()
        h_min = self.altitude_for_footprint(fp.base_px * resolution_m_px)
        return h_min, h_min * fp.h_ratio

    def level_altitude_m(self, level: int, h_min_m: float, h_max_m: float) -> float:
        """Height above ground of a level inside a band; the footprint is linear in height."""
        return h_min_m + (h_max_m - h_min_m) * level_to_zh(level)
