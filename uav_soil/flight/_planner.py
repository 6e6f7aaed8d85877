"""The one policy, in flight: images with their capture pose in, clamped setpoints out.

The agent runs the same :class:`~uav_soil.search.SearchPolicy` as the campaign and the env, in
*virtual pixels* of ``res = footprint_m(h_min) / image_px`` metres with home at pixel (0, 0)
(x east, y south; see :mod:`uav_soil.frames`). Levels 0..10 map linearly onto the altitude band,
so the policy's footprint grows by ``h_max / h_min`` from level 0 to 10, exactly as a pinhole
camera's does. Each image carries the pose **of its capture**; the step is taken from there and
rotated by the capture's yaw (``Observation.yaw_deg``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import shapely

from uav_soil.errors import UnknownStateError
from uav_soil.field.cellsearch import cell_waypoints, fitted_patterns
from uav_soil.field.geometry import FieldShape
from uav_soil.field.sampling import Cell
from uav_soil.frames import PixelGrid
from uav_soil.mission._mission import Mission
from uav_soil.search.patterns import PatternConfig, make_pattern
from uav_soil.search.policy import Action, HeuristicConfig, Observation, SearchPolicy
from uav_soil.vehicle._targets import Capture, Setpoint
from uav_soil.world.camera import LEVELS, Footprint

__all__ = ["Decision", "FlightPlanner", "plan_summary"]


@dataclass(frozen=True, slots=True)
class Decision:
    """What the planner made of one capture."""

    found: bool
    """The found criteria hold on this image."""
    soil_fraction: float
    """Share of soil pixels in the binary image."""
    level: int
    """Level of the capture height."""
    action: Action | None
    """The policy's action (None when found)."""
    setpoint: Setpoint
    """Next setpoint (the capture point itself when found), clamped."""
    clamped: bool
    """Whether the policy's target had to be moved into the area or band."""


class FlightPlanner:
    """Mission → SearchPolicy in virtual pixels, and captures → setpoints.

    With a ``cell`` (a sampling flight) the search starts at the cell's sample point with the
    method's pattern fitted to the cell (:mod:`uav_soil.field.cellsearch`), setpoints are
    kept inside the cell as well as the field, ``rng`` is the flight's one stream, and
    ``remembered_px`` (blobs sampled or exhausted in earlier cells, world px) is carried in."""

    def __init__(self, mission: Mission, *, cell: Cell | None = None,
                 rng: np.random.Generator | None = None,
                 remembered_px: tuple[tuple[float, float], ...] = (),
                 taken_ne: tuple[tuple[float, float], ...] = (),
                 spacing_m: float = 0.0) -> None:
        self.mission = mission
        self.taken_ne = taken_ne
        """Cores already taken in this cell: a found point nearer than ``spacing_m`` to one
        is not a new core (a composite sample's cores are distinct spots)."""
        self.spacing_m = spacing_m
        band, cam = mission.altitude, mission.camera
        self.res_m = mission.res_m
        self.grid = PixelGrid(self.res_m)
        self.footprint = Footprint(base_px=float(cam.image_px), image_px=cam.image_px,
                                   zoom_per_zh=band.h_max_m / band.h_min_m - 1.0)
        a = mission.area
        # bounds in px: x from the west edge to the east edge, y from the north edge (smallest
        # y) to the south edge.
        self.bounds = (a.east_min_m / self.res_m, -a.north_max_m / self.res_m,
                       a.east_max_m / self.res_m, -a.north_min_m / self.res_m)
        s = mission.search
        half_m = min(-a.north_min_m, a.north_max_m, -a.east_min_m, a.east_max_m)
        amp_m = s.lissajous_amplitude_m or 0.96 * half_m
        amp_px = amp_m / self.res_m
        points = s.lissajous_points or max(8, int(round(408.0 * amp_px / 480.0)))
        self.patterns = PatternConfig(spacing=float(cam.image_px), lissajous_amplitude=amp_px,
                                      lissajous_a=s.lissajous_a, lissajous_b=s.lissajous_b,
                                      lissajous_points=points)
        self.heuristic = HeuristicConfig(theta=s.theta, on_sighting=s.on_sighting,
                                         f_means=s.f_means)
        spec = s.spec
        center = (0.0, 0.0)
        self.cell = cell
        self._cell_room = None
        if cell is None:
            self.waypoints = make_pattern(spec.pattern, self.patterns, center, self.bounds)
        else:
            # [sampling] max_offset_m: the search stays that close to the planned point
            room = cell.search_room(mission.sampling.max_offset_m)
            r = self.res_m
            e0, n0, e1, n1 = room.bounds
            center, self.bounds = cell.center_px(r), (e0 / r, -n1 / r, e1 / r, -n0 / r)
            self.patterns = fitted_patterns(center, self.bounds, spacing=float(cam.image_px),
                                            lissajous_a=s.lissajous_a,
                                            lissajous_b=s.lissajous_b)
            cell_px = shapely.transform(room, lambda xy: xy * np.array([1 / r, -1 / r]))
            self.waypoints = cell_waypoints(spec.pattern, self.patterns, center, self.bounds,
                                            cell_px)
            self._cell_room = room.intersection(a.shape.inset(a.geofence_margin_m))
        self.policy = SearchPolicy(spec, center=center, bounds=self.bounds,
                                   footprint=self.footprint, patterns=self.patterns,
                                   heuristic=self.heuristic, waypoints=self.waypoints)
        self.policy.remember_exhausted(remembered_px)
        self.rng = rng if rng is not None else np.random.default_rng(s.seed)

    # -- conversions ---------------------------------------------------------------------

    def binary(self, image: np.ndarray) -> np.ndarray:
        """The policy's boolean image: resized to image_px (INTER_AREA) and thresholded at
        half scale (a segmentation is 0 / 255)."""
        img = np.asarray(image)
        if img.dtype == bool:
            img = img.astype(np.uint8) * 255
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        n = self.mission.camera.image_px
        if img.shape != (n, n):
            img = cv2.resize(img, (n, n), interpolation=cv2.INTER_AREA)
        return np.asarray(img >= 128)

    def start_setpoint(self) -> Setpoint:
        band = self.mission.altitude
        return Setpoint(0.0, 0.0, -band.altitude(band.start_level), self.mission.search.yaw_deg)

    def clamp(self, sp: Setpoint) -> tuple[Setpoint, bool]:
        """Keep a setpoint inside the area (with its margin) and the band. An unknown (non-
        finite) north, east or height never becomes a target (home, the lowest level): it
        raises UnknownStateError and the caller holds or ends. An unknown yaw is the
        mission's heading."""
        m = self.mission
        if not all(math.isfinite(v) for v in (sp.north_m, sp.east_m, sp.down_m)):
            raise UnknownStateError(f"refusing a setpoint with an unknown position {sp}")
        n, e, h = sp.north_m, sp.east_m, -sp.down_m
        yaw = sp.yaw_deg if math.isfinite(sp.yaw_deg) else m.search.yaw_deg
        cn, ce = m.area.clamp(n, e)
        room = self._cell_room
        if room is not None and not room.is_empty and not room.covers(shapely.Point(ce, cn)):
            cn, ce = FieldShape.nearest_in(room, cn, ce)  # the cell's search stays in it
        ch = m.altitude.clamp(h)
        out = Setpoint(cn, ce, -ch, yaw % 360.0)
        changed = (not sp.is_finite() or abs(cn - sp.north_m) > 1e-9
                   or abs(ce - sp.east_m) > 1e-9 or abs(ch + sp.down_m) > 1e-9)
        return out, changed

    def decide(self, cap: Capture) -> Decision:
        """One search step: the found check, else the policy's action as a setpoint."""
        m = self.mission
        if not all(math.isfinite(v) for v in (cap.north_m, cap.east_m, cap.height_m)):
            raise UnknownStateError(
                f"capture {cap.index} has an unknown pose (N {cap.north_m}, E {cap.east_m}, "
                f"h {cap.height_m}): no decision is made from it")
        binary = self.binary(cap.image)
        frac = float(binary.mean())
        level = m.altitude.level(cap.height_m)
        # Found needs a height in the band (half a level of slack): one taken far below the
        # band's floor or above its top is not a level-k image.
        slack = max(m.altitude.level_spacing_m / 2.0, m.speeds.arrive_tolerance_m)
        height_valid = m.altitude.contains(cap.height_m, slack)
        yaw = cap.yaw_deg if math.isfinite(cap.yaw_deg) else m.search.yaw_deg
        x, y = self.grid.to_px(cap.north_m, cap.east_m)
        fresh = all(math.dist((cap.north_m, cap.east_m), t) >= self.spacing_m
                    for t in self.taken_ne)
        if height_valid and level <= m.found.max_level and frac > m.found.soil_fraction \
                and fresh:
            sp, clamped = self.clamp(Setpoint(cap.north_m, cap.east_m, -cap.height_m, yaw))
            return Decision(True, frac, level, None, sp, clamped)
        action = self.policy.act(Observation(x, y, level, binary, yaw), self.rng)
        tn, te = self.grid.to_ne(x + action.dx, y + action.dy)
        new_level = min(LEVELS, max(0, level + int(action.dlevel)))
        target = Setpoint(tn, te, -m.altitude.altitude(new_level), m.search.yaw_deg)
        sp, clamped = self.clamp(target)
        return Decision(False, frac, level, action, sp, clamped)


def plan_summary(mission: Mission) -> dict[str, object]:
    """The dry-run plan: area, altitudes, pattern, footprint, spacing, worst-case time and
    energy against the vehicle's endurance."""
    pl = FlightPlanner(mission)
    m = mission
    cam = m.camera.model
    band = m.altitude
    wp = pl.waypoints * pl.res_m
    seg = np.hypot(np.diff(wp[:, 0], prepend=0.0), np.diff(wp[:, 1], prepend=0.0))
    pattern_len = float(seg.sum())
    # Worst case per step: one footprint at h_max horizontally (the explore step's bound) plus
    # one level vertically, plus a settle/photo allowance of 1 s.
    dz = (band.h_max_m - band.h_min_m) / LEVELS
    step_s = cam.footprint_m(band.h_max_m) / m.speeds.horizontal_m_s + dz / m.speeds.vertical_m_s
    step_s += 1.0
    a = m.area
    far = max(math.hypot(n, e) for n in (a.north_min_m, a.north_max_m)
              for e in (a.east_min_m, a.east_max_m))
    takeoff_s = band.altitude(band.start_level) / m.speeds.vertical_m_s
    return_s = far / m.speeds.horizontal_m_s + band.h_max_m / m.speeds.vertical_m_s
    worst_s = takeoff_s + m.search.max_steps * step_s + return_s
    energy_wh = worst_s * m.vehicle.power_w / 3600.0
    endurance_wh = m.vehicle.endurance_s * m.vehicle.power_w / 3600.0
    usable_s = m.vehicle.endurance_s * (1.0 - m.vehicle.reserve_fraction)
    return {
        "mission": m.name,
        "file": m.path,
        "method": m.search.spec.name,
        "theta": m.search.theta,
        "area_m": {"north": [a.north_min_m, a.north_max_m], "east": [a.east_min_m, a.east_max_m],
                   "polygon_vertices": len(a.polygon_ne),
                   "geofence_margin_m": a.geofence_margin_m},
        "altitude_m": {"h_min": band.h_min_m, "h_max": band.h_max_m,
                       "start": band.altitude(band.start_level),
                       "levels": [round(band.altitude(k), 3) for k in range(LEVELS + 1)]},
        "footprint_m": {"h_min": cam.footprint_m(band.h_min_m),
                        "h_max": cam.footprint_m(band.h_max_m)},
        "virtual_pixel_m": pl.res_m,
        "gsd_m_px": {"h_min": cam.gsd_m_px(band.h_min_m), "h_max": cam.gsd_m_px(band.h_max_m)},
        "spacing_m": cam.spacing_m(band.h_min_m),
        "pattern": {"name": m.search.spec.pattern, "waypoints": len(wp),
                    "length_m": pattern_len},
        "max_steps": m.search.max_steps,
        "found": {"soil_fraction": m.found.soil_fraction, "max_level": m.found.max_level},
        "on_found": m.on_found,
        "worst_case_time_s": worst_s,
        "worst_case_energy_wh": energy_wh,
        "endurance_s": m.vehicle.endurance_s,
        "endurance_energy_wh": endurance_wh,
        "reserve_fraction": m.vehicle.reserve_fraction,
        "usable_s": usable_s,
        "fits_endurance": worst_s <= usable_s,
    }
