"""The world a mission's ``[sim]`` section makes, recomputed from the same seed and flags
as sim-vehicle draws it: to judge whether a found point lies in soil (the agent), to draw
the true soil under a replay (the view) and to check that the area fits it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uav_soil.errors import ConfigError
from uav_soil.field.world import world_size_px
from uav_soil.mission._area import Area
from uav_soil.mission._mission import Mission
from uav_soil.world import MapConfig, SoilMap, generate_map, load_map_png

__all__ = ["SimWorld", "sim_map_size_px", "sim_world"]


@dataclass(frozen=True)
class SimWorld:
    """The simulator's soil map, recomputed: home at the centre pixel."""

    soil: SoilMap
    res_m: float

    @classmethod
    def generate(cls, seed: int, size_px: int, res_m: float, abundance: float | None
                 ) -> SimWorld:
        rng = np.random.default_rng(seed)  # the simulator's recipe (sim_vehicle.world.World)
        soil = generate_map(rng, config=MapConfig(size_px=size_px), abundance=abundance)
        return cls(soil, res_m)

    def extent_ne_m(self) -> tuple[float, float, float, float]:
        """The map's ground extent (north_min, north_max, east_min, east_max), metres from
        home; the simulator's fence box is this plus its margin."""
        cx, cy = self.soil.center_px
        return (-(self.soil.height_px - 1 - cy) * self.res_m, cy * self.res_m,
                -cx * self.res_m, (self.soil.width_px - 1 - cx) * self.res_m)

    def check_area(self, area: Area) -> None:
        """ConfigError unless every target the agent can command (the area inset by its
        geofence margin) lies on the simulated map."""
        n0, n1, e0, e1 = self.extent_ne_m()
        k = area.geofence_margin_m
        need = (area.north_min_m + k, area.north_max_m - k, area.east_min_m + k,
                area.east_max_m - k)
        if need[0] < n0 - 1e-9 or need[1] > n1 + 1e-9 or need[2] < e0 - 1e-9 \
                or need[3] > e1 + 1e-9:
            raise ConfigError(
                f"mission area (inset by its {k:g} m geofence margin: N {need[0]:+.1f} … "
                f"{need[1]:+.1f} m, E {need[2]:+.1f} … {need[3]:+.1f} m) does not fit the "
                f"simulated world (N {n0:+.1f} … {n1:+.1f} m, E {e0:+.1f} … {e1:+.1f} m): "
                "enlarge [sim] size_px or resolution_m_px, or shrink [area]")

    def to_px(self, north_m: float, east_m: float) -> tuple[float, float]:
        cx, cy = self.soil.center_px
        return cx + east_m / self.res_m, cy - north_m / self.res_m

    def is_soil_ne(self, north_m: float, east_m: float) -> bool:
        return self.soil.is_soil(*self.to_px(north_m, east_m))

    def soil_fraction_ne(self, north_m: float, east_m: float, side_m: float) -> float:
        """True soil share of the square of side ``side_m`` centred on a point."""
        x, y = self.to_px(north_m, east_m)
        half = max(1, int(round(side_m / self.res_m / 2)))
        xi, yi = int(round(x)), int(round(y))
        m = self.soil.mask
        win = m[max(0, yi - half):yi + half + 1, max(0, xi - half):xi + half + 1]
        return float(np.count_nonzero(win)) / max(1, (2 * half + 1) ** 2)


def sim_map_size_px(mission: Mission) -> int:
    """The simulated map's side: the mission's, grown to cover a boundary field."""
    if not mission.area.boundary_path:
        return mission.sim.size_px
    return world_size_px(mission.area.shape.bounds_ne, mission.sim.resolution_m_px,
                         at_least_px=mission.sim.size_px)


def sim_world(mission: Mission, seed: int) -> SimWorld:
    """The world sim-vehicle flies for ``mission`` and ``seed`` (fly --sim's flags)."""
    s = mission.sim
    if s.map_png:
        return SimWorld(load_map_png(s.map_png, s.resolution_m_px), s.resolution_m_px)
    return SimWorld.generate(seed, sim_map_size_px(mission), s.resolution_m_px,
                             s.abundance if s.abundance > 0 else None)
