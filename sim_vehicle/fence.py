"""The vehicle's geofence: polygons uploaded over the mission protocol, else the world's box.

Sans-IO like the rest of the autopilot: :meth:`GeoFence.on_message` takes a decoded mission
message of ``mission_type`` FENCE and returns the replies; :meth:`GeoFence.inside` is the one
question the failsafes, the setpoint checks and the arming checks ask.

Upload (the vehicle pulls): MISSION_COUNT → MISSION_REQUEST_INT(0) … each MISSION_ITEM_INT
answered with the next request, and the last with MISSION_ACK. A repeated or early item is
answered by re-requesting the one expected (so a lost request or item costs one retry of the
client), and the last item repeated after the upload by the same ACK again (a lost ACK).
More items than the flavour holds are refused at once with MAV_MISSION_NO_SPACE (PX4 keeps
64 fence points; ArduCopter 4.7 SITL took 60 and refused 70 and more). The polygons are
checked when the last item arrives (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION/_EXCLUSION
only, param1 = the polygon's vertex count on each of its items, >= 3 vertices, lat/lon in
range, a simple polygon); a refused upload keeps the previous fence, as both autopilots do.

Download: MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT → MISSION_ITEM_INT and
MISSION_REQUEST → MISSION_ITEM (degrees as floats); the client's MISSION_ACK ends it.

Geometry: the vertices are converted to the world's local metres (pymap3d about home) and
kept as shapely polygons (x east, y north): inside = in some inclusion polygon and in no
exclusion polygon, and below the height limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import shapely
from shapely import Point, Polygon

from sim_vehicle.mav import Msg, mavlink

if TYPE_CHECKING:
    from sim_vehicle.world import World

__all__ = ["FENCE_LIMITS", "FenceItem", "GeoFence"]

M = mavlink
_INCL = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
_EXCL = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT,
                     M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
FENCE_LIMITS = {"px4": 64, "ardupilot": 60}
"""Fence items each flavour stores (PX4's dataman; ArduCopter 4.7 SITL as measured)."""


@dataclass(frozen=True, slots=True)
class FenceItem:
    """One stored fence vertex, as it came (and goes back) on the wire."""

    command: int
    """MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION or _EXCLUSION."""
    frame: int
    """MAV_FRAME of the item."""
    vertex_count: int
    """param1: the vertex count of the polygon this vertex belongs to."""
    lat_e7: int
    """Latitude, degrees × 1e7."""
    lon_e7: int
    """Longitude, degrees × 1e7."""


def polygons_of(items: list[FenceItem]) -> list[tuple[int, list[FenceItem]]] | int:
    """The items grouped into (command, vertices) polygons, or the MAV_MISSION_RESULT that
    refuses them."""
    out: list[tuple[int, list[FenceItem]]] = []
    i = 0
    while i < len(items):
        first = items[i]
        n = first.vertex_count
        if first.command not in (_INCL, _EXCL):
            return M.MAV_MISSION_UNSUPPORTED
        if n < 3 or i + n > len(items):
            return M.MAV_MISSION_INVALID_PARAM1
        poly = items[i:i + n]
        if any(it.command != first.command or it.vertex_count != n for it in poly):
            return M.MAV_MISSION_INVALID_PARAM1
        if any(it.frame not in _FRAMES for it in poly):
            return M.MAV_MISSION_UNSUPPORTED_FRAME
        if any(abs(it.lat_e7) > 900_000_000 for it in poly):
            return M.MAV_MISSION_INVALID_PARAM5_X
        if any(abs(it.lon_e7) > 1_800_000_000 for it in poly):
            return M.MAV_MISSION_INVALID_PARAM6_Y
        out.append((first.command, poly))
        i += n
    return out


class GeoFence:
    """The fence of one simulated vehicle and the fence half of its mission protocol."""

    def __init__(self, world: World, *, max_items: int) -> None:
        self.world = world
        self.max_items = max_items
        self.items: list[FenceItem] = []
        """The fence in force, as uploaded (empty: the world's box applies)."""
        self.inclusions: list[Polygon] = []
        """Inclusion polygons in local metres (x east, y north)."""
        self.exclusions: list[Polygon] = []
        """Exclusion polygons in local metres."""
        self.uploads_accepted = 0
        """Fence uploads taken."""
        self.uploads_refused = 0
        """Fence uploads refused (the previous fence kept)."""
        self._incoming: list[FenceItem] | None = None
        self._finished: tuple[int, int] | None = None  # (last seq, result) of the last upload
        self._expected = 0
        self._count = 0

    # -- the question everyone asks ------------------------------------------------------

    @property
    def uploaded(self) -> bool:
        return bool(self.inclusions or self.exclusions)

    def inside(self, north_m: float, east_m: float, down_m: float, max_height_m: float) -> bool:
        """Whether a point is allowed: below the height limit and inside the uploaded
        polygons (in an inclusion, in no exclusion) or, with none uploaded, the world's box."""
        if not self.uploaded:
            return self.world.inside_fence(north_m, east_m, down_m, max_height_m)
        if not all(math.isfinite(v) for v in (north_m, east_m, down_m)):
            return False
        if -down_m > max_height_m:
            return False
        p = Point(east_m, north_m)
        if self.inclusions and not any(poly.covers(p) for poly in self.inclusions):
            return False
        return not any(poly.contains(p) for poly in self.exclusions)

    # -- the protocol --------------------------------------------------------------------

    def on_message(self, m: Msg, src_sys: int, src_comp: int) -> list[Msg]:
        t = m.get_msgId()
        fence = M.MAV_MISSION_TYPE_FENCE

        def ack(result: int) -> list[Msg]:
            return [M.MAVLink_mission_ack_message(src_sys, src_comp, result, fence)]

        if t == M.MAVLINK_MSG_ID_MISSION_COUNT:
            return self._on_count(int(m.count), src_sys, src_comp)
        if t in (M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_MISSION_ITEM):
            return self._on_item(m, t == M.MAVLINK_MSG_ID_MISSION_ITEM_INT, src_sys, src_comp)
        if t == M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
            return [M.MAVLink_mission_count_message(src_sys, src_comp, len(self.items), fence)]
        if t in (M.MAVLINK_MSG_ID_MISSION_REQUEST_INT, M.MAVLINK_MSG_ID_MISSION_REQUEST):
            seq = int(m.seq)
            if not 0 <= seq < len(self.items):
                return ack(M.MAV_MISSION_INVALID_SEQUENCE)
            return [self._item_msg(seq, t == M.MAVLINK_MSG_ID_MISSION_REQUEST_INT, src_sys,
                                   src_comp)]
        if t == M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL:
            self._incoming = None
            self._store([], [], [])
            return ack(M.MAV_MISSION_ACCEPTED)
        if t == M.MAVLINK_MSG_ID_MISSION_ACK:
            if self._incoming is not None and int(m.type) == M.MAV_MISSION_OPERATION_CANCELLED:
                self._incoming = None  # the client gave up its upload
            return []
        return []

    def _on_count(self, count: int, src_sys: int, src_comp: int) -> list[Msg]:
        fence = M.MAV_MISSION_TYPE_FENCE
        if count > self.max_items:
            self.uploads_refused += 1
            self._incoming = None
            return [M.MAVLink_mission_ack_message(src_sys, src_comp, M.MAV_MISSION_NO_SPACE,
                                                  fence)]
        if count == 0:
            self._incoming = None
            self._store([], [], [])
            self.uploads_accepted += 1
            return [M.MAVLink_mission_ack_message(src_sys, src_comp, M.MAV_MISSION_ACCEPTED,
                                                  fence)]
        self._incoming, self._expected, self._count = [], 0, count
        self._finished = None
        return [M.MAVLink_mission_request_int_message(src_sys, src_comp, 0, fence)]

    def _on_item(self, m: Msg, is_int: bool, src_sys: int, src_comp: int) -> list[Msg]:
        fence = M.MAV_MISSION_TYPE_FENCE
        if self._incoming is None:
            if self._finished is not None and int(m.seq) == self._finished[0]:
                # our ACK was lost and the client sent its last item again: ACK again
                return [M.MAVLink_mission_ack_message(src_sys, src_comp, self._finished[1],
                                                      fence)]
            return [M.MAVLink_mission_ack_message(src_sys, src_comp,
                                                  M.MAV_MISSION_INVALID_SEQUENCE, fence)]
        seq = int(m.seq)
        if seq != self._expected:  # a repeat or one ahead: ask again for the one expected
            return [M.MAVLink_mission_request_int_message(src_sys, src_comp, self._expected,
                                                          fence)]
        p1 = float(m.param1)
        if is_int:
            lat_e7, lon_e7 = int(m.x), int(m.y)
        else:
            x, y = float(m.x), float(m.y)
            if not (math.isfinite(x) and math.isfinite(y)):
                return self._refuse(M.MAV_MISSION_INVALID_PARAM5_X, src_sys, src_comp)
            lat_e7, lon_e7 = round(x * 1e7), round(y * 1e7)
        if not math.isfinite(p1) or p1 != int(p1):
            return self._refuse(M.MAV_MISSION_INVALID_PARAM1, src_sys, src_comp)
        self._incoming.append(FenceItem(command=int(m.command), frame=int(m.frame),
                                        vertex_count=int(p1), lat_e7=lat_e7, lon_e7=lon_e7))
        self._expected += 1
        if self._expected < self._count:
            return [M.MAVLink_mission_request_int_message(src_sys, src_comp, self._expected,
                                                          fence)]
        items, self._incoming = self._incoming, None
        result = self._accept(items)
        self._finished = (seq, result)
        return [M.MAVLink_mission_ack_message(src_sys, src_comp, result, fence)]

    def _refuse(self, result: int, src_sys: int, src_comp: int) -> list[Msg]:
        self._incoming = None
        self.uploads_refused += 1
        return [M.MAVLink_mission_ack_message(src_sys, src_comp, result,
                                              M.MAV_MISSION_TYPE_FENCE)]

    def _accept(self, items: list[FenceItem]) -> int:
        groups = polygons_of(items)
        if isinstance(groups, int):
            self.uploads_refused += 1
            return groups
        incl: list[Polygon] = []
        excl: list[Polygon] = []
        alt = self.world.home[2]
        for command, verts in groups:
            ring = []
            for it in verts:
                n, e, _ = self.world.geodetic_to_ned(it.lat_e7 / 1e7, it.lon_e7 / 1e7, alt)
                ring.append((e, n))
            poly = Polygon(ring)
            if not poly.is_valid or poly.area <= 0:
                self.uploads_refused += 1
                return M.MAV_MISSION_ERROR
            shapely.prepare(poly)
            (incl if command == _INCL else excl).append(poly)
        self._store(items, incl, excl)
        self.uploads_accepted += 1
        return M.MAV_MISSION_ACCEPTED

    def _store(self, items: list[FenceItem], incl: list[Polygon], excl: list[Polygon]) -> None:
        self.items, self.inclusions, self.exclusions = list(items), incl, excl

    def _item_msg(self, seq: int, as_int: bool, src_sys: int, src_comp: int) -> Msg:
        it = self.items[seq]
        fence = M.MAV_MISSION_TYPE_FENCE
        if as_int:
            return M.MAVLink_mission_item_int_message(
                src_sys, src_comp, seq, it.frame, it.command, 0, 1, float(it.vertex_count),
                0.0, 0.0, 0.0, it.lat_e7, it.lon_e7, 0.0, fence)
        return M.MAVLink_mission_item_message(
            src_sys, src_comp, seq, it.frame, it.command, 0, 1, float(it.vertex_count), 0.0,
            0.0, 0.0, it.lat_e7 / 1e7, it.lon_e7 / 1e7, 0.0, fence)
