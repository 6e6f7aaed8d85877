"""Autopilot logic: modes, arming checks, commands, parameters, failsafes and telemetry.

Pure and sans-IO: :meth:`Autopilot.handle` takes a decoded message and returns the replies
(from component 1; routing and commands are :mod:`sim_vehicle.inbound`'s); :meth:`Autopilot.step`
advances one physics tick (failsafes -> control -> dynamics -> mode transitions);
:meth:`Autopilot.message` builds a telemetry message on demand. This module holds the state, the
tick and the mode changes every part shares.
Sim time comes from a :class:`~sim_vehicle.clock.SimClock`; the two things real autopilots
time in *wall* time (offboard setpoint loss; heartbeats, in the vehicle) use a
:class:`~sim_vehicle.clock.WallClock`.

Strictness (what real autopilots refuse, so an agent meets it here first): OFFBOARD without a
recent setpoint, arming before the position estimate is good (ArduPilot: GUIDED too), NaN/inf
or out-of-fence setpoints (ignored and counted in :class:`Counters`), disarming in the air
without the force magic number, manual modes without RC.

What they do by themselves on the ground, in sim time: both disarm a vehicle left armed on the
ground (PX4 COM_DISARM_PRFLT before a take-off and COM_DISARM_LAND after a landing, in any
mode; ArduPilot DISARM_DELAY, and LAND at once on touchdown). ArduCopter's GUIDED take-off
stays landed while the motors spool up, and a position target that arrives in that time
replaces the take-off: a landed copter never lifts for a target (ModeGuided's
``is_disarmed_or_landed``), so it idles until DISARM_DELAY disarms it. PX4 returns on every
disarm to the last mode the user chose that is not a take-off, a landing or a return
(``UserModeIntention::onDisarm``): after an OFFBOARD flight and a LAND, OFFBOARD while disarmed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from sim_vehicle import dynamics, inbound, telemetry
from sim_vehicle.clock import SimClock, WallClock
from sim_vehicle.config import VehicleConfig
from sim_vehicle.dynamics import Command, DynamicsConfig, State
from sim_vehicle.failsafes import Action, Failsafes
from sim_vehicle.fence import FENCE_LIMITS, GeoFence
from sim_vehicle.flavours import Flavour, Mode, flavour_for
from sim_vehicle.mav import Msg, mavlink
from sim_vehicle.params import ParamStore
from sim_vehicle.px4 import EventLog, HomeEstimator, statustext_chunks
from sim_vehicle.setpoints import Setpoint, SetpointHandler
from sim_vehicle.world import World

__all__ = ["Action", "Autopilot", "Counters", "Guidance", "Setpoint"]

M = mavlink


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
    takeoffs_overridden: int = 0
    """ArduPilot GUIDED take-offs replaced by a position target before leaving the ground."""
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


@dataclass
class Guidance:
    """What the autopilot's own modes fly to, set by the mode changes and the commands."""

    hold_ned_m: tuple[float, float, float]
    """Where HOLD (and the climb of TAKEOFF, the descent of LAND) keeps the vehicle, world NED."""
    hold_yaw_deg: float | None = None
    """Heading held (None: keep the current one)."""
    takeoff_down_m: float = 0.0
    """The take-off's target down, world NED."""
    taking_off: bool = False
    """A take-off is under way (ArduPilot: GUIDED until airborne)."""
    liftoff_s: float = 0.0
    """ArduPilot: sim time the GUIDED take-off leaves the ground (spooled up)."""
    rtl_phase: str = "climb"
    """RTL: climb, return, then land."""
    rtl_down_m: float = 0.0
    """RTL's return altitude, world NED down."""
    speed_limit_m_s: float | None = None
    """Horizontal speed limit (DO_CHANGE_SPEED, DO_REPOSITION; None: the airframe's)."""
    ground_since_s: float | None = 0.0
    """Sim time the armed vehicle came to rest on the ground (None: airborne or disarmed):
    the disarm delays count from it."""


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
        tn, te = world.takeoff_ne_m
        self.ekf_origin_ned_m: tuple[float, float, float] = (tn, te, 0.0)
        """Where the vehicle booted, in the world's NED metres: the origin of its
        LOCAL_POSITION_NED and of local setpoints, as a real EKF's is its first fix."""
        self.state = State(pos_ned_m=self.ekf_origin_ned_m)
        px4 = self.flavour.name == "px4"
        self.quirks: frozenset[str] = frozenset(
            q for q in config.quirks if px4 or q == "duplicate-camera")
        """The opt-in real-PX4 behaviour in force (:mod:`sim_vehicle.px4`)."""
        self.mode: Mode = Mode.MANUAL if "manual-mode" in self.quirks else self.flavour.boot_mode
        self.mode_after_disarm: Mode = self.mode
        """PX4: the mode every disarm returns to (the user's last one that arms)."""
        self.home = HomeEstimator(origin_ned_m=self.ekf_origin_ned_m,
                                  drift="home-drift" in self.quirks,
                                  rng=np.random.default_rng([config.seed, config.sysid, 0x40E]))
        """Home as the autopilot estimates it; LOCAL_POSITION_NED stays about the EKF origin."""
        self.events = EventLog()
        self._text_id = 0
        self.armed = False
        self.ekf_ready_s = (config.ekf_ready_s if config.ekf_ready_s is not None
                            else self.flavour.ekf_ready_s)
        self.setpoints = SetpointHandler(self.counters)
        """The offboard/guided target and the checks a new one passes."""
        self.outbox: list[Msg] = []
        """Broadcast messages (STATUSTEXT, heartbeats on failsafe) for the vehicle to send."""
        self._base_dyn = config.dynamics
        self._dyn = self._dynamics_config()
        self.guidance = Guidance(hold_ned_m=self.ekf_origin_ned_m)
        """What the autopilot's own modes fly to; the commands (:mod:`.inbound`) set it."""
        self.failsafes = Failsafes()
        """The failsafes' latches and the action they delay."""
        self._flown = False
        """Airborne since arming (PX4's disarm delay is COM_DISARM_LAND then)."""
        self._disarmed_since: float | None = None
        self.battery_swaps = 0
        """Batteries swapped on the ground (``SIM_BAT_SWAP_S``)."""
        self._accel_ned = (0.0, 0.0, 0.0)
        self.report_offset_ne_m = (0.0, 0.0)
        """Reported minus estimated horizontal position this tick (the estimate's white
        noise; set by the vehicle's realism pipeline)."""
        self.report_vel_ne_m_s = (0.0, 0.0)
        """Ground velocity the wind adds beyond the controlled one (reported with it)."""
        self.disturbance_accel_ne_m_s2 = (0.0, 0.0)
        """Drag the thrust leans against (wind): it tilts the body."""
        self.mode_changes = 0
        """Mode changes so far (heartbeats are re-sent when it moves)."""
        self.requested_intervals: dict[int, float] = {}
        """SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM requests (msg id -> interval µs, -1 off,
        0 default) for the vehicle's stream scheduler to pick up."""

    # --- parameters & config -------------------------------------------------------------------

    def p(self, key: str, default: float = math.nan) -> float:
        return self.params.get(key) if self.params.has(key) else default

    @property
    def setpoint(self) -> Setpoint | None:
        """The current offboard/guided target (None: hold where it is)."""
        return self.setpoints.current

    @setpoint.setter
    def setpoint(self, sp: Setpoint | None) -> None:
        self.setpoints.current = sp

    def params_changed(self) -> None:
        """A parameter was set: the dynamics limits follow it."""
        self._dyn = self._dynamics_config()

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
                "battery_frac": self.state.battery_frac, "battery_swaps": self.battery_swaps,
                "sim_time_s": self.clock.time_s,
                "counters": self.counters.as_dict()}

    @property
    def home_lla(self) -> tuple[float, float, float]:
        """The current home (lat, lon, alt AMSL): what HOME_POSITION and relative_alt use."""
        return self.world.ned_to_geodetic(*self.home.home_ned_m)

    def to_local_ned(self, world_ned_m: tuple[float, float, float]
                     ) -> tuple[float, float, float]:
        """World NED (map centre) -> the vehicle's local NED (about its EKF origin)."""
        o = self.ekf_origin_ned_m
        return (world_ned_m[0] - o[0], world_ned_m[1] - o[1], world_ned_m[2] - o[2])

    def from_local_ned(self, local_ned_m: tuple[float, float, float]
                       ) -> tuple[float, float, float]:
        """The vehicle's local NED -> world NED."""
        o = self.ekf_origin_ned_m
        return (local_ned_m[0] + o[0], local_ned_m[1] + o[1], local_ned_m[2] + o[2])

    def height_above_home_m(self) -> float:
        """Height above the current home: GLOBAL_POSITION_INT and the camera's relative_alt."""
        return -self.state.pos_ned_m[2] - self.home.alt_offset_m

    def text(self, severity: int, text: str) -> None:
        """Say ``text`` in a STATUSTEXT (PX4: chunked as PX4 does)."""
        if self.flavour.name == "px4":
            self.outbox.extend(statustext_chunks(severity, text, self._text_id))
            self._text_id += 1
        else:
            self.outbox.append(M.MAVLink_statustext_message(severity, text.encode()[:50]))

    # --- mode changes --------------------------------------------------------------------------

    def set_mode(self, mode: Mode) -> None:
        """Enter ``mode`` from where the vehicle is (a delayed failsafe action is dropped)."""
        if mode != self.mode:
            self.mode_changes += 1
        self.mode = mode
        self.failsafes.cancel()
        s = self.state
        # Every mode starts from where the vehicle is: hold, the climb of RTL and takeoff, the
        # descent of land all keep this horizontal position until told otherwise.
        g = self.guidance
        g.hold_ned_m = (s.pos_ned_m[0], s.pos_ned_m[1], s.pos_ned_m[2] if self.in_air else 0.0)
        g.hold_yaw_deg = s.yaw_deg
        if mode == Mode.RTL:
            g.rtl_phase = "climb"
            cap = max(self.fence_alt_m - 0.5, 1.0)
            g.rtl_down_m = -min(max(s.height_m, self.p("rtl_alt_m", 10.0)), cap)
        if mode == Mode.LAND:
            g.hold_ned_m = (s.pos_ned_m[0], s.pos_ned_m[1], 0.0)
        if mode != Mode.OFFBOARD:
            g.taking_off = mode == Mode.TAKEOFF
        if mode == Mode.OFFBOARD and self.flavour.name == "ardupilot":
            self.setpoint = None  # GUIDED starts by holding where it is

    def user_mode(self) -> None:
        """The mode now is one a user (a ground station, the agent) chose: PX4 keeps it for
        after a disarm unless it is one that cannot arm (LAND, RTL) or a take-off."""
        if self.flavour.name == "px4" and self.mode not in (Mode.LAND, Mode.RTL, Mode.TAKEOFF):
            self.mode_after_disarm = self.mode

    def disarm(self, text: str) -> None:
        """Disarm (commanded or by the autopilot itself); PX4 then takes its after-disarm
        mode, the heartbeat says so at once."""
        self.armed = False
        self.guidance.ground_since_s = None
        self.guidance.taking_off = False
        self._flown = False
        if self.flavour.name == "px4" and self.mode != self.mode_after_disarm:
            self.set_mode(self.mode_after_disarm)
        if text:
            self.text(M.MAV_SEVERITY_INFO, text)
        self.outbox.append(self.heartbeat())

    # --- the tick ------------------------------------------------------------------------------

    def step(self) -> None:
        """One physics tick: failsafes -> control -> dynamics -> mode transitions."""
        self.failsafes.check(self)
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
            self._flown = True
            self.home.on_takeoff(self.clock.time_s)
        if self.home.step(self.clock.time_s):
            self.outbox.append(self.message(M.MAVLINK_MSG_ID_HOME_POSITION))

    def _control(self) -> Command:
        if not self.armed:
            return Command(motors_on=False)
        s = self.state
        g = self.guidance
        lim = g.speed_limit_m_s
        hn, he, hd = g.hold_ned_m
        if self.mode in (Mode.HOLD, Mode.MANUAL):
            return Command(motors_on=True, pos_ne_m=(hn, he), down_m=hd, yaw_deg=g.hold_yaw_deg,
                           max_speed_h_m_s=lim)
        if self.mode == Mode.TAKEOFF:
            return Command(motors_on=True, pos_ne_m=(hn, he), down_m=g.takeoff_down_m,
                           yaw_deg=g.hold_yaw_deg)
        if self.mode == Mode.LAND:
            return Command(motors_on=True, pos_ne_m=(hn, he), down_m=None,
                           vel_ned_m_s=(0.0, 0.0, self.p("land_speed_m_s", 0.7)),
                           yaw_deg=g.hold_yaw_deg)
        if self.mode == Mode.RTL:
            if g.rtl_phase == "climb":
                return Command(motors_on=True, pos_ne_m=(hn, he), down_m=g.rtl_down_m)
            if g.rtl_phase == "return":
                return Command(motors_on=True, pos_ne_m=self.home.home_ned_m[:2],
                               down_m=g.rtl_down_m,
                               max_speed_h_m_s=lim)
            return Command(motors_on=True, pos_ne_m=self.home.home_ned_m[:2], down_m=None,
                           vel_ned_m_s=(0.0, 0.0, self.p("land_speed_m_s", 0.7)))
        # OFFBOARD / GUIDED
        if self.flavour.name == "ardupilot" and s.on_ground and (
                not g.taking_off or self.clock.time_s < g.liftoff_s):
            # Landed in GUIDED: ground idle, whatever the target, until a take-off spooled up.
            return Command(motors_on=True, pos_ne_m=(hn, he), down_m=0.0, yaw_deg=g.hold_yaw_deg)
        sp = self.setpoint
        if (sp is not None and sp.vel_ned_m_s is not None and sp.pos_ned_m is None
                and self.wall.now() - sp.wall_s > self.p("of_loss_t_s", 3.0)):
            # ArduPilot's GUID_TIMEOUT: a stale velocity target becomes a stop.
            self.setpoint = sp = Setpoint((s.pos_ned_m[0], s.pos_ned_m[1], s.pos_ned_m[2]),
                                          None, None, math.inf)
        if sp is None:
            return Command(motors_on=True, pos_ne_m=(hn, he), down_m=hd, yaw_deg=g.hold_yaw_deg)
        pos, vel = sp.pos_ned_m, sp.vel_ned_m_s or (0.0, 0.0, 0.0)
        return Command(motors_on=True, pos_ne_m=(pos[0], pos[1]) if pos else None,
                       down_m=pos[2] if pos else None, vel_ned_m_s=vel,
                       yaw_deg=sp.yaw_deg if sp.yaw_deg is not None else g.hold_yaw_deg,
                       max_speed_h_m_s=lim)

    def _transitions(self) -> None:
        s = self.state
        g = self.guidance
        now = self.clock.time_s
        if self.mode == Mode.TAKEOFF and abs(s.pos_ned_m[2] - g.takeoff_down_m) < 0.15:
            hn, he, _ = g.hold_ned_m
            self.set_mode(Mode.HOLD)
            self.user_mode()  # PX4's commander selects Hold as the user's mode
            g.hold_ned_m = (hn, he, g.takeoff_down_m)  # hold the takeoff altitude
            self.outbox.append(self.heartbeat())
        if g.taking_off and self.mode == Mode.OFFBOARD and self.in_air:
            g.taking_off = False
        if self.mode == Mode.RTL:
            if g.rtl_phase == "climb" and abs(s.pos_ned_m[2] - g.rtl_down_m) < 0.3:
                g.rtl_phase = "return"
            elif g.rtl_phase == "return" and math.hypot(
                    s.pos_ned_m[0] - self.home.home_ned_m[0],
                    s.pos_ned_m[1] - self.home.home_ned_m[1]) < max(
                    self.p("acc_rad_m", 1.0), 0.3) and s.speed_h_m_s < 0.5:
                g.rtl_phase = "land"
        if not self.armed:
            g.ground_since_s = None
            self._swap_battery(now)
            return
        self._disarmed_since = None
        if s.battery_frac <= 0.0 and not s.on_ground:
            return
        if not s.on_ground:
            g.ground_since_s = None
            return
        landing = self.mode == Mode.LAND or (self.mode == Mode.RTL and g.rtl_phase == "land")
        px4 = self.flavour.name == "px4"
        if g.ground_since_s is None:
            g.ground_since_s = now
            if px4 and self._flown:
                self.text(M.MAV_SEVERITY_INFO, "Landing detected")
        # PX4: COM_DISARM_LAND once it has flown, in any mode; ArduPilot: LAND disarms on
        # touchdown, any other mode after DISARM_DELAY.
        by_landing = self._flown if px4 else landing
        delay = self.p("disarm_land_s", 1.5) if by_landing else self.p("disarm_prflt_s", 10.0)
        if self.mode == Mode.TAKEOFF or g.taking_off:
            g.ground_since_s = now
        elif delay > 0 and now - g.ground_since_s >= delay:
            if not px4:
                text = "Disarming motors"
            else:
                text = ("Disarmed by landing" if by_landing
                        else "Disarmed by auto preflight disarming")
            self.disarm(text)

    def _swap_battery(self, now: float) -> None:
        """A person swaps the battery once the vehicle has stood disarmed on the ground for
        ``SIM_BAT_SWAP_S`` (0: never); a full one resets the battery failsafes."""
        swap_s = self.p("bat_swap_s", 0.0)
        if swap_s <= 0.0 or not self.state.on_ground or self.state.battery_frac >= 1.0:
            self._disarmed_since = None
            return
        if self._disarmed_since is None:
            self._disarmed_since = now
        elif now - self._disarmed_since >= swap_s:
            self.state = replace(self.state, battery_frac=1.0)
            self.failsafes.bat_low_latched = self.failsafes.bat_crit_latched = False
            self._disarmed_since = None
            self.battery_swaps += 1
            self.text(M.MAV_SEVERITY_INFO, "Battery swapped: 100 %")

    # --- inbound (sim_vehicle.inbound) ---------------------------------------------------------

    def handle(self, msg: Msg, src_sys: int, src_comp: int) -> list[Msg]:
        """React to one message; returns the replies (component 1) for the sender's link."""
        return inbound.handle(self, msg, src_sys, src_comp)

    # --- outbound ------------------------------------------------------------------------------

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
        # holding against drag takes a thrust component opposite to it: tilt into the wind
        an -= self.disturbance_accel_ne_m_s2[0]
        ae -= self.disturbance_accel_ne_m_s2[1]
        psi = math.radians(self.state.yaw_deg)
        fwd = an * math.cos(psi) + ae * math.sin(psi)
        right = -an * math.sin(psi) + ae * math.cos(psi)
        g = dynamics.GRAVITY_M_S2
        pitch = -math.atan2(fwd, g) if self.armed and self.in_air else 0.0
        roll = math.atan2(right, g) if self.armed and self.in_air else 0.0
        yaw = psi if psi <= math.pi else psi - 2 * math.pi
        return roll, pitch, yaw
