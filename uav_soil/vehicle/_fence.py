"""The field as the autopilot's fence: upload and read-back over the MAVLink mission protocol.

Sans-IO first (events in, messages out, like h11): :class:`FenceUpload` and
:class:`FenceDownload` take the messages received (:meth:`~_Transfer.receive`) and the clock
(:meth:`~_Transfer.tick`) and return the messages to send; they never touch a socket or a
clock of their own. :func:`run_transfer` drives one over the agent's :class:`MavLink`, and
:func:`upload_fence` is what ``fly --upload-fence`` calls.

Upload (``mission_type`` FENCE): MISSION_COUNT → the vehicle pulls each item with
MISSION_REQUEST_INT (or the older MISSION_REQUEST, answered with MISSION_ITEM_INT as MAVSDK
does) → MISSION_ACK. A re-request is answered again; silence past ``timeout_s`` re-sends the
last message (the count, or the last item) up to ``retries`` times, then the upload is
cancelled (MISSION_ACK OPERATION_CANCELLED) and fails. A refusal fails with the
MAV_MISSION_RESULT name. Download (the read-back): MISSION_REQUEST_LIST → MISSION_COUNT →
MISSION_REQUEST_INT(seq) … → MISSION_ACK, with the same timeouts.

Each fence vertex is one MISSION_ITEM_INT: MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION for the
field's exterior, _EXCLUSION for each hole, param1 = the polygon's vertex count, x/y =
latitude/longitude × 1e7 in MAV_FRAME_GLOBAL. The field is first simplified to the
autopilot's vertex limit with :func:`uav_soil.field.geometry.fence_rings` (never smaller than
the field inset by the mission's margin).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import shapely

from uav_soil.errors import ConfigError, FenceError, VehicleError
from uav_soil.field.geometry import FenceRings, FieldShape, fence_rings
from uav_soil.frames import LocalFrame
from uav_soil.vehicle._link import MavLink, Msg, mavlink
from uav_soil.vehicle.flavours import all_flavours

if TYPE_CHECKING:
    from uav_soil.vehicle._vehicle import Vehicle

__all__ = ["FenceDownload", "FenceItem", "FenceUpload", "compare_items",
           "describe_preview", "fence_items", "fence_preview", "run_transfer", "upload_fence",
           "upload_mission_fence"]

M = mavlink
PointNE = tuple[float, float]
FENCE = M.MAV_MISSION_TYPE_FENCE
INCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
EXCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
_MISSION_TYPES = frozenset({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK",
                            "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM"})


def result_name(code: int) -> str:
    """The MAV_MISSION_RESULT name of a MISSION_ACK type."""
    e = M.enums["MAV_MISSION_RESULT"]
    return e[code].name if code in e else f"MAV_MISSION_RESULT {code}"


@dataclass(frozen=True, kw_only=True)
class FenceItem:
    """One fence vertex as it goes on the wire."""

    command: int
    """MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION or _EXCLUSION."""
    vertex_count: int
    """param1: the vertex count of this vertex's polygon (>= 3)."""
    lat_e7: int
    """Latitude, degrees × 1e7 (MAV_FRAME_GLOBAL)."""
    lon_e7: int
    """Longitude, degrees × 1e7."""

    def __post_init__(self) -> None:
        if self.command not in (INCLUSION, EXCLUSION):
            raise ConfigError(f"not a polygon fence command: {self.command}")
        if self.vertex_count < 3:
            raise ConfigError(f"a fence polygon needs >= 3 vertices, got {self.vertex_count}")
        if not (abs(self.lat_e7) <= 900_000_000 and abs(self.lon_e7) <= 1_800_000_000):
            raise ConfigError(f"fence vertex out of range: {self.lat_e7}, {self.lon_e7}")

    def message(self, seq: int, target_system: int, target_component: int) -> Msg:
        return M.MAVLink_mission_item_int_message(
            target_system, target_component, seq, M.MAV_FRAME_GLOBAL, self.command, 0, 1,
            float(self.vertex_count), 0.0, 0.0, 0.0, self.lat_e7, self.lon_e7, 0.0, FENCE)


def fence_items(rings: FenceRings, frame: LocalFrame) -> tuple[FenceItem, ...]:
    """The fence items of simplified field rings (local metres about ``frame``'s home)."""
    out: list[FenceItem] = []
    for command, ring in ((INCLUSION, rings.inclusion_ne),
                          *((EXCLUSION, r) for r in rings.exclusions_ne)):
        for n, e in ring:
            g = frame.to_geodetic(n, e, 0.0)
            out.append(FenceItem(command=command, vertex_count=len(ring),
                                 lat_e7=round(g.lat_deg * 1e7), lon_e7=round(g.lon_deg * 1e7)))
    return tuple(out)


def compare_items(sent: tuple[FenceItem, ...], got: tuple[FenceItem, ...],
                  tolerance_e7: int = 1) -> str | None:
    """What differs between the fence sent and the one read back (None: the same). Positions
    may differ by ``tolerance_e7`` (1e-7 degree, about 1 cm: an autopilot storing doubles)."""
    if len(sent) != len(got):
        return f"the vehicle holds {len(got)} fence items, {len(sent)} were sent"
    for i, (a, b) in enumerate(zip(sent, got, strict=True)):
        if a.command != b.command or a.vertex_count != b.vertex_count:
            return (f"fence item {i}: command {b.command} of a {b.vertex_count}-vertex "
                    f"polygon read back, {a.command} of {a.vertex_count} sent")
        if abs(a.lat_e7 - b.lat_e7) > tolerance_e7 or abs(a.lon_e7 - b.lon_e7) > tolerance_e7:
            return (f"fence item {i}: ({b.lat_e7 / 1e7:.7f}, {b.lon_e7 / 1e7:.7f}) read back, "
                    f"({a.lat_e7 / 1e7:.7f}, {a.lon_e7 / 1e7:.7f}) sent")
    return None


class _Transfer:
    """What an upload and a download share: the addressing, the timer and its retries."""

    def __init__(self, *, target_system: int, own_system: int, target_component: int = 1,
                 timeout_s: float = 1.5, retries: int = 5) -> None:
        if not (math.isfinite(timeout_s) and 0.01 <= timeout_s <= 60.0):
            raise ConfigError(f"fence timeout must be in [0.01, 60] s, got {timeout_s}")
        if not 0 <= retries <= 50:
            raise ConfigError(f"fence retries must be in [0, 50], got {retries}")
        self.target_system = target_system
        self.target_component = target_component
        self.own_system = own_system
        self.timeout_s = timeout_s
        self.retries = retries
        self.error: str | None = None
        """Why the transfer failed (None while running or when done)."""
        self.done = False
        """The transfer completed."""
        self.resends = 0
        """Messages sent again after a timeout."""
        self._last: Msg | None = None
        self._tries = 0
        self._deadline = math.inf
        self._waiting_for = ""

    @property
    def finished(self) -> bool:
        return self.done or self.error is not None

    @property
    def deadline_s(self) -> float:
        """When :meth:`tick` next has something to do."""
        return self._deadline

    def _for_us(self, m: Msg) -> bool:
        return (m.get_srcSystem() == self.target_system
                and m.get_srcComponent() == self.target_component
                and int(getattr(m, "mission_type", 0)) == FENCE
                and getattr(m, "target_system", 0) in (0, self.own_system))

    def _send(self, msg: Msg, now_s: float, waiting_for: str) -> list[Msg]:
        self._last, self._tries, self._waiting_for = msg, 0, waiting_for
        self._deadline = now_s + self.timeout_s
        return [msg]

    def _fail(self, why: str) -> list[Msg]:
        self.error = why
        self._deadline = math.inf
        return []

    def _ack(self, result: int) -> Msg:
        return M.MAVLink_mission_ack_message(self.target_system, self.target_component, result,
                                             FENCE)

    def tick(self, now_s: float) -> list[Msg]:
        """Time passes: past the deadline, send the last message again, or give up."""
        if self.finished or now_s < self._deadline or self._last is None:
            return []
        if self._tries >= self.retries:
            self._fail(f"no {self._waiting_for} from the vehicle after {self._tries + 1} "
                       f"attempts of {self.timeout_s:.2f} s")
            return [self._ack(M.MAV_MISSION_OPERATION_CANCELLED)]
        self._tries += 1
        self.resends += 1
        self._deadline = now_s + self.timeout_s
        return [self._last]

    def receive(self, m: Msg, now_s: float) -> list[Msg]:  # pragma: no cover - overridden
        raise NotImplementedError


class FenceUpload(_Transfer):
    """Upload fence items (sans-IO): ``start``, then ``receive`` and ``tick`` until
    ``finished``; ``error`` says why it failed."""

    def __init__(self, items: tuple[FenceItem, ...], **kw: Any) -> None:
        super().__init__(**kw)
        self.items = items
        self.rerequests = 0
        """Items the vehicle asked for again."""
        self._highest = -1

    def start(self, now_s: float) -> list[Msg]:
        return self._send(M.MAVLink_mission_count_message(
            self.target_system, self.target_component, len(self.items), FENCE), now_s,
            "MISSION_REQUEST_INT for item 0")

    def receive(self, m: Msg, now_s: float) -> list[Msg]:
        if self.finished or not self._for_us(m):
            return []
        t = m.get_type()
        n = len(self.items)
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(m.seq)
            if not 0 <= seq < n:
                self._fail(f"the vehicle asked for fence item {seq} of {n}")
                return [self._ack(M.MAV_MISSION_INVALID_SEQUENCE)]
            if seq <= self._highest:
                self.rerequests += 1
            self._highest = max(self._highest, seq)
            nxt = (f"MISSION_REQUEST_INT for item {seq + 1}" if seq + 1 < n
                   else "MISSION_ACK")
            return self._send(self.items[seq].message(seq, self.target_system,
                                                      self.target_component), now_s, nxt)
        if t == "MISSION_ACK":
            result = int(m.type)
            if result != M.MAV_MISSION_ACCEPTED:
                return self._fail(f"the vehicle refused the fence of {n} vertices: "
                                  f"{result_name(result)}")
            if self._highest != n - 1:
                return self._fail(f"the vehicle acknowledged the fence after "
                                  f"{self._highest + 1} of {n} items")
            self.done = True
            self._deadline = math.inf
        return []


class FenceDownload(_Transfer):
    """Read the vehicle's fence back (sans-IO); ``items`` when ``done``."""

    def __init__(self, **kw: Any) -> None:
        super().__init__(**kw)
        self.items: tuple[FenceItem, ...] = ()
        self._got: list[FenceItem] = []
        self._count: int | None = None

    def start(self, now_s: float) -> list[Msg]:
        return self._send(M.MAVLink_mission_request_list_message(
            self.target_system, self.target_component, FENCE), now_s, "MISSION_COUNT")

    def _request(self, seq: int, now_s: float) -> list[Msg]:
        return self._send(M.MAVLink_mission_request_int_message(
            self.target_system, self.target_component, seq, FENCE), now_s,
            f"MISSION_ITEM_INT {seq}")

    def receive(self, m: Msg, now_s: float) -> list[Msg]:
        if self.finished or not self._for_us(m):
            return []
        t = m.get_type()
        if t == "MISSION_COUNT" and self._count is None:
            self._count = int(m.count)
            if self._count == 0:
                self.done = True
                self._deadline = math.inf
                return [self._ack(M.MAV_MISSION_ACCEPTED)]
            return self._request(0, now_s)
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM") and self._count is not None:
            if int(m.seq) != len(self._got):
                return []  # a late duplicate: the timer asks again if ours was lost
            if t == "MISSION_ITEM_INT":
                lat, lon = int(m.x), int(m.y)
            else:
                lat, lon = round(float(m.x) * 1e7), round(float(m.y) * 1e7)
            try:
                self._got.append(FenceItem(command=int(m.command),
                                           vertex_count=int(float(m.param1)),
                                           lat_e7=lat, lon_e7=lon))
            except (ConfigError, ValueError, OverflowError) as exc:
                self._fail(f"fence item {int(m.seq)} read back is not a polygon vertex: {exc}")
                return [self._ack(M.MAV_MISSION_ERROR)]
            if len(self._got) < self._count:
                return self._request(len(self._got), now_s)
            self.items = tuple(self._got)
            self.done = True
            self._deadline = math.inf
            return [self._ack(M.MAV_MISSION_ACCEPTED)]
        if t == "MISSION_ACK" and int(m.type) != M.MAV_MISSION_ACCEPTED:
            return self._fail(f"the vehicle refused the fence download: "
                              f"{result_name(int(m.type))}")
        return []


async def run_transfer(link: MavLink, transfer: FenceUpload | FenceDownload, *,
                       guard: Callable[[], None] | None = None) -> None:
    """Drive a transfer over a link until it finishes (bounded by its own retries); the
    ``guard`` (the vehicle's override and interrupt checks) runs between events."""
    inbox: deque[Msg] = deque()
    wake = asyncio.Event()

    def feed(m: Msg) -> bool:
        if m.get_type() in _MISSION_TYPES:
            inbox.append(m)
            wake.set()
        return False  # never resolves: a listener for the transfer's lifetime

    hook = link.expect(feed)  # cancelling it removes the listener
    try:
        for out in transfer.start(time.monotonic()):
            link.send(out)
        while not transfer.finished:
            if guard is not None:
                guard()
            while inbox and not transfer.finished:
                for out in transfer.receive(inbox.popleft(), time.monotonic()):
                    link.send(out)
            for out in transfer.tick(time.monotonic()):
                link.send(out)
            if transfer.finished:
                break
            wake.clear()
            left = transfer.deadline_s - time.monotonic()
            if not inbox:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(wake.wait(), timeout=max(0.001, min(left, 0.1)))
    finally:
        hook.cancel()


async def _set_param(vehicle: Vehicle, name: str, value: float, *, timeout_s: float,
                     retries: int) -> None:
    """PARAM_SET, confirmed by the PARAM_VALUE echo (INT32 on ArduPilot)."""
    link = vehicle.link
    for _ in range(retries + 1):
        vehicle.check()
        fut = link.expect(lambda m: m.get_type() == "PARAM_VALUE"
                          and m.get_srcSystem() == vehicle.sysid
                          and str(m.param_id).split("\x00", 1)[0] == name)
        link.send(M.MAVLink_param_set_message(vehicle.sysid, 1, name.encode(), float(value),
                                              M.MAV_PARAM_TYPE_INT32))
        try:
            echo = await asyncio.wait_for(fut, timeout_s)
        except TimeoutError:
            continue
        finally:
            fut.cancel()
        if float(echo.param_value) == float(value):
            return
        raise FenceError(f"{name} stays {echo.param_value:g} after setting it to {value:g}")
    raise FenceError(f"{name}: no PARAM_VALUE echo after {retries + 1} attempts")


async def upload_fence(vehicle: Vehicle, shape: FieldShape, margin_m: float,
                       frame: LocalFrame, *, timeout_s: float = 1.5,
                       retries: int = 5) -> dict[str, Any]:
    """Simplify the field to the autopilot's limit, upload it, read it back and compare; on
    ArduPilot then set FENCE_ENABLE = 1 (it enforces nothing until then). Returns what was
    done (for the events and the summary); any failure is one FenceError."""
    try:
        fl = vehicle.flavour
    except VehicleError as exc:
        raise FenceError(f"no known fence vertex limit: {exc}") from exc
    limit = fl.fence_vertex_limit
    try:
        rings = fence_rings(shape, margin_m=margin_m, max_vertices=limit)
    except ConfigError as exc:
        raise FenceError(f"fence for {vehicle.autopilot}: {exc}") from exc
    items = fence_items(rings, frame)
    t0 = time.monotonic()
    kw: dict[str, Any] = {"target_system": vehicle.sysid,
                          "own_system": vehicle.link.mav.srcSystem,
                          "timeout_s": timeout_s, "retries": retries}
    up = FenceUpload(items, **kw)
    await run_transfer(vehicle.link, up, guard=vehicle.check)
    if up.error:
        raise FenceError(f"fence upload: {up.error}")
    down = FenceDownload(**kw)
    await run_transfer(vehicle.link, down, guard=vehicle.check)
    if down.error:
        raise FenceError(f"fence read-back: {down.error}")
    diff = compare_items(items, down.items)
    if diff:
        raise FenceError(f"fence read-back differs: {diff}")
    enabled = False
    if fl.fence_enable_param is not None:
        await _set_param(vehicle, fl.fence_enable_param, 1, timeout_s=timeout_s,
                         retries=retries)
        enabled = True
    return {"vertices": len(items), "limit": limit, "polygons": 1 + len(rings.exclusions_ne),
            "tolerance_m": rings.tolerance_m, "outside_field_m": rings.outside_field_m,
            "field_vertices": shape.vertex_count, "margin_m": margin_m,
            "fence_enable_set": enabled, "resends": up.resends + down.resends,
            "rerequests": up.rerequests, "wall_s": time.monotonic() - t0}


async def upload_mission_fence(vehicle: Vehicle, shape: FieldShape, margin_m: float, *,
                               takeoff_ne: tuple[PointNE, PointNE] | None = None,
                               timeout_s: float = 1.5, retries: int = 5) -> dict[str, Any]:
    """``fly --upload-fence``: the mission's area as the vehicle's fence, placed in the field
    frame (the field where it lies on the Earth, whatever the take-off point). A take-off
    point outside the field adds the corridor of its straight leg in
    (:func:`with_takeoff_corridor`), so the vehicle is inside its fence from arming on."""
    if vehicle.frame is None:
        raise FenceError("fence upload needs the vehicle's home position")
    if takeoff_ne is not None:
        shape = with_takeoff_corridor(shape, takeoff_ne)
    out = await upload_fence(vehicle, shape, margin_m, vehicle.frame, timeout_s=timeout_s,
                             retries=retries)
    out["takeoff_corridor"] = takeoff_ne is not None
    return out


TAKEOFF_CORRIDOR_M = 5.0
"""Half-width of the fence corridor round the leg from a take-off point outside the field:
GNSS error and hover wander, with room to spare."""


def with_takeoff_corridor(shape: FieldShape,
                          leg_ne: tuple[PointNE, PointNE]) -> FieldShape:
    """The field joined with the corridor of a take-off leg (a rectangle round the segment,
    :data:`TAKEOFF_CORRIDOR_M` each side and beyond each end)."""
    (n0, e0), (n1, e1) = leg_ne
    corridor = shapely.LineString([(e0, n0), (e1, n1)]).buffer(
        TAKEOFF_CORRIDOR_M, cap_style="square", join_style="mitre")
    joined = shape.polygon.union(corridor)
    if not isinstance(joined, shapely.Polygon):  # the leg always touches the field
        raise FenceError("the take-off corridor does not join the field")
    return FieldShape(joined)


def fence_preview(shape: FieldShape, margin_m: float) -> dict[str, dict[str, Any]]:
    """What ``--upload-fence`` would upload on each autopilot (``fly --dry-run``): vertices,
    tolerance and reach outside the field, or why it cannot be made."""
    out: dict[str, dict[str, Any]] = {}
    for fl in all_flavours():
        name, limit = fl.name, fl.fence_vertex_limit
        try:
            r = fence_rings(shape, margin_m=margin_m, max_vertices=limit)
        except ConfigError as exc:
            out[name] = {"limit": limit, "error": str(exc)}
            continue
        out[name] = {"limit": limit, "vertices": r.vertex_count, "tolerance_m": r.tolerance_m,
                     "outside_field_m": r.outside_field_m}
    return out


def describe_preview(preview: dict[str, dict[str, Any]], field_vertices: int) -> str:
    """One line of :func:`fence_preview` for the dry-run plan."""
    parts = []
    labels = {f.name: f.label for f in all_flavours()}
    for name, p in preview.items():
        label = labels.get(name, name)
        if "error" in p:
            parts.append(f"{label} (limit {p['limit']}): CANNOT: {p['error']}")
        elif p["tolerance_m"] == 0:
            parts.append(f"{label}: {p['vertices']} vertices as they are")
        else:
            parts.append(f"{label}: {p['vertices']} of {field_vertices} vertices (tolerance "
                         f"{p['tolerance_m']:.1f} m, up to {p['outside_field_m']:.1f} m "
                         "outside the field)")
    return "; ".join(parts)
