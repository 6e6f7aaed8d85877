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

from sim_vehicle import dynamics, failsafes, inbound, telemetry
from sim_vehicle.clock import SimClock, WallClock
from sim_vehicle.config import VehicleConfig
from sim_vehicle.dynamics import Command, DynamicsConfig, State
from sim_vehicle.failsafes import Action
from sim_vehicle.fence import FENCE_LIMITS, GeoFence
from sim_vehicle.flavours import Flavour, Mode, flavour_for
from sim_vehicle.mav import Msg, mavlink
from sim_vehicle.params import ParamStore
from sim_vehicle.px4 import EventLog, HomeEstimator, statustext_chunks
from sim_vehicle.setpoints import Setpoint
from sim_vehicle.world import World

__all__ = ["Action", "Autopilot", "Counters", "Setpoint"]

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
        self.setpoint: Setpoint | None = None
        self.outbox: list[Msg] = []
        """Broadcast messages (STATUSTEXT, heartbeats on failsafe) for the vehicle to send."""
        self._base_dyn = config.dynamics
        self._dyn = self._dynamics_config()
        self._hold_ned: tuple[float, float, float] = self.ekf_origin_ned_m
        self._hold_yaw: float | None = None
        self._takeoff_down_m = 0.0
        self._taking_off = False
        self._liftoff_s = 0.0
        """ArduPilot: sim time the GUIDED take-off leaves the ground (spooled up)."""
        self._flown = False
        """Airborne since arming (PX4's disarm delay is COM_DISARM_LAND then)."""
        self._rtl_phase = "climb"
        self._rtl_down_m = 0.0
        self._speed_limit: float | None = None
        self._ground_since: float | None = 0.0
        self._pending: tuple[Action, float, str] | None = None
        self._fence_latched = False
        self._bat_low_latched = False
        self._bat_crit_latched = False
        self._disarmed_since: float | None = None
        self.battery_swaps = 0
        """Batteries swapped on the ground (``SIM_BAT_SWAP_S``)."""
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

    def user_mode(self) -> None:
        """The mode now is one a user (a ground station, the agent) chose: PX4 keeps it for
        after a disarm unless it is one that cannot arm (LAND, RTL) or a take-off."""
        if self.flavour.name == "px4" and self.mode not in (Mode.LAND, Mode.RTL, Mode.TAKEOFF):
            self.mode_after_disarm = self.mode

    def disarm(self, text: str) -> None:
        """Disarm (commanded or by the autopilot itself); PX4 then takes its after-disarm
        mode, the heartbeat says so at once."""
        self.armed = False
        self._ground_since = None
        self._taking_off = False
        self._flown = False
        if self.flavour.name == "px4" and self.mode != self.mode_after_disarm:
            self._set_mode(self.mode_after_disarm)
        if text:
            self._text(M.MAV_SEVERITY_INFO, text)
        self.outbox.append(self.heartbeat())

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
            self._flown = True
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
        if self.flavour.name == "ardupilot" and s.on_ground and (
                not self._taking_off or self.clock.time_s < self._liftoff_s):
            # Landed in GUIDED: ground idle, whatever the target, until a take-off spooled up.
            return Command(motors_on=True, pos_ne_m=(hn, he), down_m=0.0, yaw_deg=self._hold_yaw)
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
            self.user_mode()  # PX4's commander selects Hold as the user's mode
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
            self._swap_battery(now)
            return
        self._disarmed_since = None
        if s.battery_frac <= 0.0 and not s.on_ground:
            return
        if not s.on_ground:
            self._ground_since = None
            return
        landing = self.mode == Mode.LAND or (self.mode == Mode.RTL and self._rtl_phase == "land")
        px4 = self.flavour.name == "px4"
        if self._ground_since is None:
            self._ground_since = now
            if px4 and self._flown:
                self._text(M.MAV_SEVERITY_INFO, "Landing detected")
        # PX4: COM_DISARM_LAND once it has flown, in any mode; ArduPilot: LAND disarms on
        # touchdown, any other mode after DISARM_DELAY.
        by_landing = self._flown if px4 else landing
        delay = self.p("disarm_land_s", 1.5) if by_landing else self.p("disarm_prflt_s", 10.0)
        if self.mode == Mode.TAKEOFF or self._taking_off:
            self._ground_since = now
        elif delay > 0 and now - self._ground_since >= delay:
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
            self._bat_low_latched = self._bat_crit_latched = False
            self._disarmed_since = None
            self.battery_swaps += 1
            self._text(M.MAV_SEVERITY_INFO, "Battery swapped: 100 %")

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
        psi = math.radians(self.state.yaw_deg)
        fwd = an * math.cos(psi) + ae * math.sin(psi)
        right = -an * math.sin(psi) + ae * math.cos(psi)
        g = dynamics.GRAVITY_M_S2
        pitch = -math.atan2(fwd, g) if self.armed and self.in_air else 0.0
        roll = math.atan2(right, g) if self.armed and self.in_air else 0.0
        yaw = psi if psi <= math.pi else psi - 2 * math.pi
        return roll, pitch, yaw
