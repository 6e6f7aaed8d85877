"""Autopilot logic: modes, arming checks, commands, parameters, failsafes and telemetry.

Pure and sans-IO: :meth:`Autopilot.handle` takes a decoded message and returns the replies
(from component 1); :meth:`Autopilot.step` advances one physics tick (failsafes -> control ->
dynamics -> mode transitions); :meth:`Autopilot.message` builds a telemetry message on demand.
Sim time comes from a :class:`~sim_vehicle.clock.SimClock`; the two things real autopilots
time in *wall* time (offboard setpoint loss; heartbeats, in the vehicle) use a
:class:`~sim_vehicle.clock.WallClock`.

Strictness (what real autopilots refuse, so an agent meets it here first): OFFBOARD without a
recent setpoint, arming before the position estimate is good (ArduPilot: GUIDED too), NaN/inf
or out-of-fence setpoints (ignored and counted in :class:`Counters`), disarming in the air
without the force magic number, manual modes without RC.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from sim_vehicle import dynamics, failsafes, protocol, setpoints, telemetry
from sim_vehicle.clock import SimClock, WallClock
from sim_vehicle.config import VehicleConfig
from sim_vehicle.dynamics import Command, DynamicsConfig, State
from sim_vehicle.failsafes import Action
from sim_vehicle.fence import FENCE_LIMITS, GeoFence
from sim_vehicle.flavours import Flavour, Mode, flavour_for
from sim_vehicle.mav import COMPID_AUTOPILOT, Msg, mavlink
from sim_vehicle.params import ParamStore
from sim_vehicle.px4 import EventLog, HomeEstimator, statustext_chunks
from sim_vehicle.setpoints import Setpoint
from sim_vehicle.world import World

__all__ = ["Action", "Autopilot", "Counters", "Setpoint"]

M = mavlink
_CAMERA_MSGS = frozenset({259, 260, 261, 262, 263, 269, 270, 271})
_CAMERA_CMDS = frozenset({M.MAV_CMD_IMAGE_START_CAPTURE, M.MAV_CMD_IMAGE_STOP_CAPTURE,
                          M.MAV_CMD_REQUEST_CAMERA_INFORMATION,
                          M.MAV_CMD_REQUEST_CAMERA_SETTINGS,
                          M.MAV_CMD_REQUEST_STORAGE_INFORMATION,
                          M.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS,
                          M.MAV_CMD_SET_CAMERA_MODE, M.MAV_CMD_VIDEO_START_CAPTURE,
                          M.MAV_CMD_VIDEO_STOP_CAPTURE})
_FORCE_DISARM = 21196
_MISSION_MSGS = frozenset({M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_MISSION_COUNT,
                           M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, M.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
                           M.MAVLINK_MSG_ID_MISSION_REQUEST, M.MAVLINK_MSG_ID_MISSION_ITEM_INT,
                           M.MAVLINK_MSG_ID_MISSION_ITEM, M.MAVLINK_MSG_ID_MISSION_ACK})


@dataclass
class Counters:
    """What the autopilot refused or survived; exposed in status and tests."""

    setpoints_accepted: int = 0
    """Setpoints taken."""
    setpoints_rejected: int = 0
    """All refused setpoints (the sum of the next three)."""
    setpoints_nonfinite: int = 0
    """Refused for NaN/inf in a used field."""
    setpoints_out_of_fence: int = 0
    """Refused for a position outside the geofence."""
    setpoints_unsupported: int = 0
    """Refused for a frame or type mask this vehicle does not follow."""
    commands_accepted: int = 0
    """COMMAND_LONG/INT answered ACCEPTED."""
    commands_denied: int = 0
    """Answered DENIED/FAILED/TEMPORARILY_REJECTED."""
    commands_unsupported: int = 0
    """Answered UNSUPPORTED."""
    wrong_target: int = 0
    """Messages addressed to another system, ignored."""
    params_rejected: int = 0
    """PARAM_SETs refused (unknown, read-only, NaN, out of range)."""
    failsafes: list[str] = field(default_factory=list)
    """Failsafes that fired, in order: offboard_loss, geofence, battery_low, battery_critical."""

    def as_dict(self) -> dict[str, object]:
        return {k: (list(v) if isinstance(v, list) else v) for k, v in vars(self).items()}


def _finite(*v: float) -> bool:
    return all(math.isfinite(x) for x in v)


class Autopilot:
    """One simulated autopilot (component 1) and its airframe."""

    def __init__(self, *, config: VehicleConfig, world: World, clock: SimClock,
                 wall: WallClock) -> None:
        self.config = config
        self.flavour: Flavour = flavour_for(config.autopilot)
        self.world = world
        self.clock = clock
        self.wall = wall
        self.sysid = config.sysid
        self.params = ParamStore(self.flavour.params(),
                                 bytewise_ints=self.flavour.bytewise_int_params)
        self.params.set_key("sysid", float(config.sysid))
        for name, value in config.params:
            if not self.params.set(name, value):
                from sim_vehicle.errors import ConfigError
                raise ConfigError(f"parameter override {name}={value} is unknown or invalid")
        self.counters = Counters()
        self.fence = GeoFence(world, max_items=FENCE_LIMITS[self.flavour.name])
        """The geofence: uploaded polygons (mission protocol, FENCE) or the world's box."""
        self.state = State()
        px4 = self.flavour.name == "px4"
        self.quirks: frozenset[str] = frozenset(
            q for q in config.quirks if px4 or q == "duplicate-camera")
        """The opt-in real-PX4 behaviour in force (:mod:`sim_vehicle.px4`)."""
        self.mode: Mode = Mode.MANUAL if "manual-mode" in self.quirks else self.flavour.boot_mode
        self.home = HomeEstimator(origin_lla=world.home, drift="home-drift" in self.quirks,
                                  rng=np.random.default_rng([config.seed, config.sysid, 0x40E]))
        """Home as the autopilot estimates it; LOCAL_POSITION_NED stays about the EKF origin
        (the world's home)."""
        self.events = EventLog()
        self._text_id = 0
        self.armed = False
        self.ekf_ready_s = (config.ekf_ready_s if config.ekf_ready_s is not None
                            else self.flavour.ekf_ready_s)
        self.setpoint: Setpoint | None = None
        self.outbox: list[Msg] = []
        """Broadcast messages (STATUSTEXT, heartbeats on failsafe) for the vehicle to send."""
        self._base_dyn = config.dynamics
        self._dyn = self._dynamics_config()
        self._hold_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._hold_yaw: float | None = None
        self._takeoff_down_m = 0.0
        self._taking_off = False
        self._rtl_phase = "climb"
        self._rtl_down_m = 0.0
        self._speed_limit: float | None = None
        self._ground_since: float | None = 0.0
        self._pending: tuple[Action, float, str] | None = None
        self._fence_latched = False
        self._bat_low_latched = False
        self._bat_crit_latched = False
        self._accel_ned = (0.0, 0.0, 0.0)
        self._last_cmd: tuple[int, int, int, int] | None = None
        self.mode_changes = 0
        """Mode changes so far (heartbeats are re-sent when it moves)."""
        self.requested_intervals: dict[int, float] = {}
        """SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM requests (msg id -> interval µs, -1 off,
        0 default) for the vehicle's stream scheduler to pick up."""

    # --- parameters & config -------------------------------------------------------------------

    def p(self, key: str, default: float = math.nan) -> float:
        return self.params.get(key) if self.params.has(key) else default

    def _dynamics_config(self) -> DynamicsConfig:
        return replace(self._base_dyn,
                       max_speed_h_m_s=self.p("xy_vel_max_m_s", self._base_dyn.max_speed_h_m_s),
                       max_speed_up_m_s=self.p("z_vel_up_m_s", self._base_dyn.max_speed_up_m_s),
                       max_speed_down_m_s=self.p("z_vel_dn_m_s",
                                                 self._base_dyn.max_speed_down_m_s),
                       max_accel_m_s2=self.p("acc_m_s2", self._base_dyn.max_accel_m_s2),
                       hover_drain_frac_s=self.p("bat_drain_frac_s",
                                                 self._base_dyn.hover_drain_frac_s))

    @property
    def ekf_ready(self) -> bool:
        return self.clock.time_s >= self.ekf_ready_s

    @property
    def in_air(self) -> bool:
        return not self.state.on_ground

    @property
    def fence_alt_m(self) -> float:
        return self.p("gf_max_alt_m", 1000.0)

    def status(self) -> dict[str, object]:
        """A snapshot for logs and tests."""
        return {"sysid": self.sysid, "mode": self.flavour.mode_name(self.mode),
                "armed": self.armed, "pos_ned_m": list(self.state.pos_ned_m),
                "battery_frac": self.state.battery_frac, "sim_time_s": self.clock.time_s,
                "counters": self.counters.as_dict()}

    @property
    def home_lla(self) -> tuple[float, float, float]:
        """The current home (lat, lon, alt AMSL): what HOME_POSITION and relative_alt use."""
        return self.world.ned_to_geodetic(*self.home.home_ned_m)

    def height_above_home_m(self) -> float:
        """Height above the current home: GLOBAL_POSITION_INT and the camera's relative_alt."""
        return -self.state.pos_ned_m[2] - self.home.alt_offset_m

    def _text(self, severity: int, text: str) -> None:
        if self.flavour.name == "px4":
            self.outbox.extend(statustext_chunks(severity, text, self._text_id))
            self._text_id += 1
        else:
            self.outbox.append(M.MAVLink_statustext_message(severity, text.encode()[:50]))

    # --- mode changes --------------------------------------------------------------------------

    def _set_mode(self, mode: Mode) -> None:
        if mode != self.mode:
            self.mode_changes += 1
        self.mode = mode
        self._pending = None
        s = self.state
        # Every mode starts from where the vehicle is: hold, the climb of RTL and takeoff, the
        # descent of land all keep this horizontal position until told otherwise.
        self._hold_ned = (s.pos_ned_m[0], s.pos_ned_m[1], s.pos_ned_m[2] if self.in_air else 0.0)
        self._hold_yaw = s.yaw_deg
        if mode == Mode.RTL:
            self._rtl_phase = "climb"
            cap = max(self.fence_alt_m - 0.5, 1.0)
            self._rtl_down_m = -min(max(s.height_m, self.p("rtl_alt_m", 10.0)), cap)
        if mode == Mode.LAND:
            self._hold_ned = (s.pos_ned_m[0], s.pos_ned_m[1], 0.0)
        if mode != Mode.OFFBOARD:
            self._taking_off = mode == Mode.TAKEOFF
        if mode == Mode.OFFBOARD and self.flavour.name == "ardupilot":
            self.setpoint = None  # GUIDED starts by holding where it is

    # --- the tick ------------------------------------------------------------------------------

    def step(self) -> None:
        """One physics tick: failsafes -> control -> dynamics -> mode transitions."""
        failsafes.check(self)
        cmd = self._control()
        before = self.state.vel_ned_m_s
        dt = self.clock.dt_s
        self.state = dynamics.step(self.state, cmd, dt, self._dyn)
        after = self.state.vel_ned_m_s
        self._accel_ned = ((after[0] - before[0]) / dt, (after[1] - before[1]) / dt,
                           (after[2] - before[2]) / dt)
        self.clock.tick()
        self._transitions()
        if self.armed and self.in_air:
            self.home.on_takeoff(self.clock.time_s)
        if self.home.step(self.clock.time_s):
            self.outbox.append(self.message(M.MAVLINK_MSG_ID_HOME_POSITION))

    def _control(self) -> Command:
        if not self.armed:
            return Command(motors_on=False)
        s = self.state
        lim = self._speed_limit
        hn, he, hd = self._hold_ned
        if self.mode in (Mode.HOLD, Mode.MANUAL):
            return Command(motors_on=True, pos_ne_m=(hn, he), down_m=hd, yaw_deg=self._hold_yaw,
                           max_speed_h_m_s=lim)
        if self.mode == Mode.TAKEOFF:
            return Command(motors_on=True, pos_ne_m=(hn, he), down_m=self._takeoff_down_m,
                           yaw_deg=self._hold_yaw)
        if self.mode == Mode.LAND:
            return Command(motors_on=True, pos_ne_m=(hn, he), down_m=None,
                           vel_ned_m_s=(0.0, 0.0, self.p("land_speed_m_s", 0.7)),
                           yaw_deg=self._hold_yaw)
        if self.mode == Mode.RTL:
            if self._rtl_phase == "climb":
                return Command(motors_on=True, pos_ne_m=(hn, he), down_m=self._rtl_down_m)
            if self._rtl_phase == "return":
                return Command(motors_on=True, pos_ne_m=self.home.home_ned_m[:2],
                               down_m=self._rtl_down_m,
                               max_speed_h_m_s=lim)
            return Command(motors_on=True, pos_ne_m=self.home.home_ned_m[:2], down_m=None,
                           vel_ned_m_s=(0.0, 0.0, self.p("land_speed_m_s", 0.7)))
        # OFFBOARD / GUIDED
        sp = self.setpoint
        if (sp is not None and sp.vel_ned_m_s is not None and sp.pos_ned_m is None
                and self.wall.now() - sp.wall_s > self.p("of_loss_t_s", 3.0)):
            # ArduPilot's GUID_TIMEOUT: a stale velocity target becomes a stop.
            self.setpoint = sp = Setpoint((s.pos_ned_m[0], s.pos_ned_m[1], s.pos_ned_m[2]),
                                          None, None, math.inf)
        if sp is None:
            return Command(motors_on=True, pos_ne_m=(hn, he), down_m=hd, yaw_deg=self._hold_yaw)
        pos, vel = sp.pos_ned_m, sp.vel_ned_m_s or (0.0, 0.0, 0.0)
        return Command(motors_on=True, pos_ne_m=(pos[0], pos[1]) if pos else None,
                       down_m=pos[2] if pos else None, vel_ned_m_s=vel,
                       yaw_deg=sp.yaw_deg if sp.yaw_deg is not None else self._hold_yaw,
                       max_speed_h_m_s=lim)

    def _transitions(self) -> None:
        s = self.state
        now = self.clock.time_s
        if self.mode == Mode.TAKEOFF and abs(s.pos_ned_m[2] - self._takeoff_down_m) < 0.15:
            hn, he, _ = self._hold_ned
            self._set_mode(Mode.HOLD)
            self._hold_ned = (hn, he, self._takeoff_down_m)  # hold the takeoff altitude
            self.outbox.append(self.heartbeat())
        if self._taking_off and self.mode == Mode.OFFBOARD and self.in_air:
            self._taking_off = False
        if self.mode == Mode.RTL:
            if self._rtl_phase == "climb" and abs(s.pos_ned_m[2] - self._rtl_down_m) < 0.3:
                self._rtl_phase = "return"
            elif self._rtl_phase == "return" and math.hypot(
                    s.pos_ned_m[0] - self.home.home_ned_m[0],
                    s.pos_ned_m[1] - self.home.home_ned_m[1]) < max(
                    self.p("acc_rad_m", 1.0), 0.3) and s.speed_h_m_s < 0.5:
                self._rtl_phase = "land"
        if not self.armed:
            self._ground_since = None
            return
        if s.battery_frac <= 0.0 and not s.on_ground:
            return
        if not s.on_ground:
            self._ground_since = None
            return
        if self._ground_since is None:
            self._ground_since = now
        landing = self.mode == Mode.LAND or (self.mode == Mode.RTL and self._rtl_phase == "land")
        delay = self.p("disarm_land_s", 1.5) if landing else self.p("disarm_prflt_s", 10.0)
        if self.mode == Mode.TAKEOFF or self._taking_off:
            self._ground_since = now
        elif delay > 0 and now - self._ground_since >= delay:
            self.armed = False
            self._ground_since = None
            self._text(M.MAV_SEVERITY_INFO, "Landed, disarmed" if landing
                       else "Disarmed: no takeoff")
            self.outbox.append(self.heartbeat())

    # --- inbound -------------------------------------------------------------------------------

    def handle(self, msg: Msg, src_sys: int, src_comp: int) -> list[Msg]:
        """React to one message; returns the replies (component 1) for the sender's link."""
        t = msg.get_msgId()
        tgt_sys = getattr(msg, "target_system", None)
        if tgt_sys is not None and tgt_sys not in (0, self.sysid):
            self.counters.wrong_target += 1
            return []
        tgt_comp = getattr(msg, "target_component", 0)
        if t in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
            if tgt_comp not in (0, COMPID_AUTOPILOT):
                return []
            return self._on_command(msg, src_sys, src_comp, tgt_comp)
        if t == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            setpoints.on_local_setpoint(self, msg)
        elif t == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT:
            setpoints.on_global_setpoint(self, msg)
        elif t == M.MAVLINK_MSG_ID_SET_MODE:
            return self._on_set_mode_msg(msg, src_sys, src_comp)
        elif t in (M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
                   M.MAVLINK_MSG_ID_PARAM_SET):
            if tgt_comp not in (0, COMPID_AUTOPILOT):
                return []
            return protocol.on_param(self, msg)
        elif (t in _MISSION_MSGS
              and int(getattr(msg, "mission_type", 0)) == M.MAV_MISSION_TYPE_FENCE):
            if tgt_comp not in (0, COMPID_AUTOPILOT):
                return []
            return self.fence.on_message(msg, src_sys, src_comp)
        elif t in (M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_MISSION_COUNT,
                   M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, M.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
                   M.MAVLINK_MSG_ID_MISSION_REQUEST, M.MAVLINK_MSG_ID_MISSION_SET_CURRENT):
            if tgt_comp not in (0, COMPID_AUTOPILOT):
                return []
            return protocol.on_mission(msg, src_sys, src_comp)
        elif t == M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
            protocol.on_request_data_stream(self, msg)
        elif t == M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL and tgt_comp in (0, COMPID_AUTOPILOT):
            return [protocol.ftp_nak(msg, src_sys, src_comp)]
        return []

    # setpoints

    # commands

    def _ack(self, command: int, result: int, src_sys: int, src_comp: int) -> Msg:
        if result == M.MAV_RESULT_ACCEPTED:
            self.counters.commands_accepted += 1
        elif result == M.MAV_RESULT_UNSUPPORTED:
            self.counters.commands_unsupported += 1
        elif result != M.MAV_RESULT_IN_PROGRESS:
            self.counters.commands_denied += 1
        return M.MAVLink_command_ack_message(command, result, 0, 0, src_sys, src_comp)

    def _on_command(self, m: Msg, src_sys: int, src_comp: int, tgt_comp: int) -> list[Msg]:
        is_int = m.get_msgId() == M.MAVLINK_MSG_ID_COMMAND_INT
        cmd = int(m.command)
        params = [float(m.param1), float(m.param2), float(m.param3), float(m.param4)]
        if is_int:
            p5, p6, p7 = float(m.x), float(m.y), float(m.z)
        else:
            p5, p6, p7 = float(m.param5), float(m.param6), float(m.param7)
        params += [p5, p6, p7]
        if tgt_comp == 0 and (cmd in _CAMERA_CMDS or (
                cmd == M.MAV_CMD_REQUEST_MESSAGE and _finite(params[0])
                and int(params[0]) in _CAMERA_MSGS)):
            return []  # broadcast camera requests are the camera's to answer
        modes_before, armed_before = self.mode_changes, self.armed
        result, extra = self._execute(cmd, params, is_int, m)
        replies: list[Msg] = []
        if self.mode_changes != modes_before or self.armed != armed_before:
            replies.append(self.heartbeat())  # state first, so client caches are fresh
        replies.append(self._ack(cmd, result, src_sys, src_comp))
        if cmd == M.MAV_CMD_DO_SET_MODE and "double-ack" in self.quirks:
            # PX4 main acknowledges DO_SET_MODE twice (seen on every one in SIH).
            replies.append(M.MAVLink_command_ack_message(cmd, result, 0, 0, src_sys, src_comp))
        replies.extend(extra)
        return replies

    def _execute(self, cmd: int, p: list[float], is_int: bool, m: Msg
                 ) -> tuple[int, list[Msg]]:
        ok, refuse = M.MAV_RESULT_ACCEPTED, self.flavour.refuse_result
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]):
                return M.MAV_RESULT_DENIED, []
            if p[0] >= 0.5:
                return self._arm(), []
            return self._disarm(force=_finite(p[1]) and int(p[1]) == _FORCE_DISARM), []
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6]), []
        if cmd == M.MAV_CMD_NAV_LAND:
            if not self.armed:
                return refuse, []
            self._set_mode(Mode.LAND)
            return ok, []
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._request_mode(Mode.RTL), []
        if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            return self._request_mode(Mode.HOLD), []
        if cmd == M.MAV_CMD_DO_SET_MODE:
            if not (math.isfinite(p[0]) and int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                return refuse, []
            mode = self.flavour.decode_mode(p[1], p[2] if self.flavour.name == "px4" else 0)
            if mode is None:
                return refuse, []
            return self._request_mode(mode), []
        if cmd == M.MAV_CMD_DO_REPOSITION:
            return self._reposition(p, is_int, m), []
        if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            if not (math.isfinite(p[1])):
                return M.MAV_RESULT_DENIED, []
            self._speed_limit = None if p[1] <= 0 else min(p[1], 50.0)
            return ok, []
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            if not math.isfinite(p[0]):
                return M.MAV_RESULT_DENIED, []
            msg = self.message(int(p[0]))
            return (ok, [msg]) if msg is not None else (M.MAV_RESULT_UNSUPPORTED, [])
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return ok, [self.message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)]
        if cmd == M.MAV_CMD_GET_HOME_POSITION:
            return ok, [self.message(M.MAVLINK_MSG_ID_HOME_POSITION)]
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not (_finite(p[0], p[1]) and 0 <= p[0] < 2**24):
                return M.MAV_RESULT_DENIED, []
            if self.message(int(p[0])) is None:
                return M.MAV_RESULT_UNSUPPORTED, []
            self.requested_intervals[int(p[0])] = p[1]
            return ok, []
        return M.MAV_RESULT_UNSUPPORTED, []

    def _arm(self) -> int:
        if self.armed:
            return M.MAV_RESULT_ACCEPTED
        refuse = self.flavour.refuse_result
        if not self.ekf_ready:
            self._text(M.MAV_SEVERITY_CRITICAL, "Arming denied: position estimate not ready")
            return M.MAV_RESULT_TEMPORARILY_REJECTED if self.flavour.name == "px4" else refuse
        if self.state.battery_frac <= self.p("bat_low_frac", 0.15):
            self._text(M.MAV_SEVERITY_CRITICAL, "Arming denied: battery low")
            return refuse
        if not self.fence.inside(*self.state.pos_ned_m, self.fence_alt_m):
            self._text(M.MAV_SEVERITY_CRITICAL, "Arming denied: outside geofence")
            return refuse
        if self.mode == Mode.MANUAL and self.flavour.name == "px4":
            # PX4 without RC: a manual mode fails the health checks; Hold/Loiter arms.
            text = "Arming denied: Resolve system health failures first\t"  # PX4's own tab
            self._text(M.MAV_SEVERITY_CRITICAL, text)
            self.outbox.append(self.events.event("commander_arm_denied_resolve_failures",
                                                 self.clock.time_boot_ms))
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if self.mode in (Mode.LAND, Mode.RTL):
            self._text(M.MAV_SEVERITY_CRITICAL, "Arming denied: mode not armable")
            return refuse
        self.armed = True
        if self.home.on_arm():
            self.outbox.append(self.message(M.MAVLINK_MSG_ID_HOME_POSITION))
        self._ground_since = self.clock.time_s
        self._bat_low_latched = self._bat_crit_latched = False
        s = self.state
        self._hold_ned = (s.pos_ned_m[0], s.pos_ned_m[1], 0.0)
        self._hold_yaw = s.yaw_deg
        return M.MAV_RESULT_ACCEPTED

    def _disarm(self, *, force: bool) -> int:
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if self.in_air and not force:
            self._text(M.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return self.flavour.refuse_result
        self.armed = False
        return M.MAV_RESULT_ACCEPTED

    def _takeoff(self, p7: float) -> int:
        refuse = self.flavour.refuse_result
        if not self.armed:
            return refuse
        if self.flavour.takeoff_in_mode is not None and self.mode != self.flavour.takeoff_in_mode:
            self._text(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: switch to GUIDED first")
            return refuse
        if math.isfinite(p7):
            alt = p7 - self.world.home[2] if self.flavour.takeoff_alt_amsl else p7
        else:
            alt = math.nan
        if not (math.isfinite(alt) and alt >= 0.5):
            alt = self.p("takeoff_alt_m", 2.5)
            if not alt >= 0.5:
                return refuse
        if alt >= self.fence_alt_m:
            self._text(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: above the fence")
            return refuse
        s = self.state
        self._takeoff_down_m = -alt
        if self.flavour.takeoff_in_mode is None:
            self._set_mode(Mode.TAKEOFF)
            self._hold_ned = (s.pos_ned_m[0], s.pos_ned_m[1], 0.0)
        else:
            if self.in_air:
                return refuse  # ArduPilot: takeoff only from the ground
            self._taking_off = True
            self.setpoint = Setpoint((s.pos_ned_m[0], s.pos_ned_m[1], -alt), None, None,
                                     math.inf)
        return M.MAV_RESULT_ACCEPTED

    def _request_mode(self, mode: Mode) -> int:
        refuse = self.flavour.refuse_result
        if mode == self.mode:
            return M.MAV_RESULT_ACCEPTED
        px4 = self.flavour.name == "px4"
        if mode == Mode.MANUAL:
            if px4 and self.armed:
                self._text(M.MAV_SEVERITY_CRITICAL, "Mode denied: no RC")
                return refuse  # on the ground PX4 takes Position/Manual (and cannot arm there)
            if self.in_air:
                # STABILIZE without RC: the RC failsafe lands at once.
                failsafes.fire(self, Action.LAND, "no_rc")
                return M.MAV_RESULT_ACCEPTED
        if mode == Mode.OFFBOARD:
            if px4:
                sp = self.setpoint
                if sp is None or self.wall.now() - sp.wall_s > self.p("of_loss_t_s", 1.0):
                    self._text(M.MAV_SEVERITY_CRITICAL, "Offboard denied: no setpoints")
                    return refuse
            elif not self.ekf_ready:
                self._text(M.MAV_SEVERITY_CRITICAL, "Mode change failed: requires position")
                return refuse
        if mode in (Mode.HOLD, Mode.RTL, Mode.LAND, Mode.TAKEOFF) and not self.ekf_ready:
            return refuse
        if mode in (Mode.RTL, Mode.LAND) and not self.armed:
            return refuse
        if mode == Mode.TAKEOFF:
            if not self.armed:
                return refuse
            self._takeoff_down_m = -self.p("takeoff_alt_m", 2.5)
        self._set_mode(mode)
        return M.MAV_RESULT_ACCEPTED

    def _reposition(self, p: list[float], is_int: bool, m: Msg) -> int:
        refuse = self.flavour.refuse_result
        if not (self.armed and self.in_air):
            return refuse
        n0, e0, d0 = self.state.pos_ned_m
        lat0, lon0, alt0 = self.world.ned_to_geodetic(n0, e0, d0)
        if is_int:
            x, y = int(m.x), int(m.y)
            lat = lat0 if x in (0, 2**31 - 1) else x / 1e7
            lon = lon0 if y in (0, 2**31 - 1) else y / 1e7
            frame = int(m.frame)
        else:
            lat = p[4] if math.isfinite(p[4]) else lat0
            lon = p[5] if math.isfinite(p[5]) else lon0
            frame = M.MAV_FRAME_GLOBAL
        z = p[6]
        if not math.isfinite(z):
            alt = alt0
        elif frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            alt = self.home_lla[2] + z
        else:
            alt = z
        if not (_finite(lat, lon, alt) and abs(lat) <= 90 and abs(lon) <= 180):
            setpoints.reject(self, "nonfinite")
            return M.MAV_RESULT_DENIED
        target = self.world.geodetic_to_ned(lat, lon, alt)
        if not self.fence.inside(*target, self.fence_alt_m):
            setpoints.reject(self, "fence")
            return M.MAV_RESULT_DENIED
        speed = p[0]
        self._speed_limit = speed if math.isfinite(speed) and speed > 0 else self._speed_limit
        self._set_mode(Mode.HOLD)
        self._hold_ned = (target[0], target[1], min(target[2], 0.0))
        if math.isfinite(p[3]):
            self._hold_yaw = math.degrees(p[3]) % 360.0
        return M.MAV_RESULT_ACCEPTED

    def _on_set_mode_msg(self, m: Msg, src_sys: int, src_comp: int) -> list[Msg]:
        # The SET_MODE message (pymavlink's set_mode for ArduPilot): custom_mode carries it all.
        before = self.mode_changes
        if not int(m.base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = self.flavour.refuse_result
        else:
            cm = int(m.custom_mode)
            if self.flavour.name == "px4":
                mode = self.flavour.decode_mode((cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
            else:
                mode = self.flavour.decode_mode(cm, 0)
            result = (self._request_mode(mode) if mode is not None
                      else self.flavour.refuse_result)
        out = [self.heartbeat()] if self.mode_changes != before else []
        return [*out, self._ack(M.MAVLINK_MSG_ID_SET_MODE, result, src_sys, src_comp)]

    # parameters, missions, streams


    def heartbeat(self) -> Msg:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode != Mode.MANUAL:
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
        elif self.flavour.name == "px4":  # Position: stabilised, from the sticks
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.mode in (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.RTL):
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        if self.counters.failsafes and self.armed and self.mode in (Mode.RTL, Mode.LAND):
            status = M.MAV_STATE_CRITICAL
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, self.flavour.mav_autopilot,
                                           base, self.flavour.custom_mode(self.mode), status, 3)

    def prearm_ok(self) -> bool:
        if self.flavour.name == "px4" and self.mode == Mode.MANUAL:
            return False  # no RC: a manual mode fails PX4's health and arming checks
        return (self.ekf_ready and self.state.battery_frac > self.p("bat_low_frac", 0.15)
                and self.fence.inside(*self.state.pos_ned_m, self.fence_alt_m))

    def message(self, msg_id: int) -> Msg | None:
        """Build telemetry message ``msg_id`` from the current state, or None if unknown."""
        return telemetry.build_message(self, msg_id)

    def attitude_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) of a multicopter tilting into its acceleration."""
        an, ae, _ = self._accel_ned
        psi = math.radians(self.state.yaw_deg)
        fwd = an * math.cos(psi) + ae * math.sin(psi)
        right = -an * math.sin(psi) + ae * math.cos(psi)
        g = dynamics.GRAVITY_M_S2
        pitch = -math.atan2(fwd, g) if self.armed and self.in_air else 0.0
        roll = math.atan2(right, g) if self.armed and self.in_air else 0.0
        yaw = psi if psi <= math.pi else psi - 2 * math.pi
        return roll, pitch, yaw
