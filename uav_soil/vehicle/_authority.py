"""Who commands the vehicle: the agent's authority as a sans-IO state machine.

Events in (a heartbeat's mode and arming, an autopilot text, the setpoint stream stopping, each
with a time) and requests from the decision loop (a mode to command, the step being done) →
decisions out (:attr:`Authority.may_command`, :attr:`Authority.may_stream`, and a
:class:`Yield` saying why authority ended). The asyncio shell (:mod:`._vehicle`) asks before
every send and moves bytes and time; the rules live here, in one place:

1. From the moment the vehicle reports a mode the agent did not ask for (or disarms while the
   agent expects it armed), the agent sends no setpoint and no mode or navigation command again,
   whatever it is doing: searching, ending, holding after Ctrl-C, returning after an error or
   waiting for a landing. The :class:`Yield` says what was pending.
2. An autopilot failsafe is not a pilot. The change is the autopilot's own when the heartbeat
   carrying it reports MAV_STATE_CRITICAL, EMERGENCY or FLIGHT_TERMINATION (PX4 reports
   CRITICAL while armed with a failsafe active, ArduCopter while any failsafe is triggered),
   when the autopilot said so in a STATUSTEXT shortly before or after (the simulator's
   "Failsafe: offboard_loss, hold", ArduCopter's "GCS Failsafe", a fence breach), or when it
   follows the agent's own setpoint stream stopping on a stall.
   Exit 3 with the autopilot's words; exit 4 stays for a person.
3. What an autopilot does by itself after a landing the agent asked for is the end of the
   agent's own step, not a person's: the disarm on the ground (PX4 COM_DISARM_LAND, ArduPilot's
   LAND), and PX4's return, in the same heartbeat or the next, to the last mode the user chose
   (here: the agent; ``UserModeIntention::onDisarm``). On the ground means the autopilot said so
   (EXTENDED_SYS_STATE, or the shell's fallback from the position): a disarm before that waits
   up to ``ground_window_s`` for the report, commanding nothing meanwhile, and is someone
   else's without it. A disarm in the air, any other mode, or a mode change on the ground
   after the disarm is still a yield.

A vehicle's authority is one object: several vehicles in one process each have their own.
"""

from __future__ import annotations

import re
from collections import deque
from dataclasses import dataclass, replace
from typing import Literal

from uav_soil.vehicle._modes import FlightMode, StatusText

__all__ = ["Authority", "Yield"]

_FAILSAFE_WORDS = re.compile(
    r"fail-?safe|geo-?fence|fence breach|breach|offboard\w* (?:signal )?(?:lost|loss)"
    r"|no offboard|connection to (?:mission computer|gcs|ground station) lost"
    r"|data ?link lost|rc (?:signal )?lost|battery (?:low|critical|failsafe)|crash",
    re.IGNORECASE)

MAV_STATE_CRITICAL = 5
MAV_STATE_EMERGENCY = 6
MAV_STATE_FLIGHT_TERMINATION = 8
_FAILSAFE_STATES = {MAV_STATE_CRITICAL: "CRITICAL", MAV_STATE_EMERGENCY: "EMERGENCY",
                    MAV_STATE_FLIGHT_TERMINATION: "FLIGHT_TERMINATION"}

_SUCCESSORS = {FlightMode.TAKEOFF: frozenset({FlightMode.HOLD}),
               FlightMode.RTL: frozenset({FlightMode.LAND})}
"""Where a mode goes by itself: PX4's take-off ends in Hold, a return ends in a landing."""

_NOT_RETURNED_TO = frozenset({FlightMode.LAND, FlightMode.RTL, FlightMode.TAKEOFF})
"""Modes PX4 never returns to after a disarm (they cannot arm, or take off)."""


def is_failsafe_text(text: str) -> bool:
    """Whether an autopilot text reports a failsafe (or a fence breach)."""
    return bool(_FAILSAFE_WORDS.search(text))


@dataclass(frozen=True, kw_only=True)
class Yield:
    """Authority ended: the vehicle did what the agent had not asked for."""

    by: Literal["pilot", "failsafe"]
    """Who took over: a person (or ground station), or the autopilot's own failsafe."""
    reason: str
    """What the vehicle reported, with the autopilot's own words when it gave any."""
    pending: str
    """What the agent was doing and what it had not yet done (never sent)."""
    autopilot_said: tuple[str, ...]
    """The autopilot's failsafe texts around the change, oldest first."""
    at_s: float
    """Time of the heartbeat that ended authority (the shell's clock)."""

    def __post_init__(self) -> None:
        if self.by not in ("pilot", "failsafe"):
            raise ValueError(f"a yield is to a pilot or a failsafe, not {self.by!r}")

    @property
    def status(self) -> str:
        """The flight's status: ``pilot_override`` or ``vehicle_failsafe``."""
        return "pilot_override" if self.by == "pilot" else "vehicle_failsafe"

    @property
    def exit_code(self) -> int:
        """4 for a person, 3 for the autopilot's failsafe."""
        return 4 if self.by == "pilot" else 3

    def message(self) -> str:
        said = f"; autopilot said: {'; '.join(self.autopilot_said)}" if self.autopilot_said \
            else ""
        return f"{self.reason}{said} (pending: {self.pending})"


class Authority:
    """The rules of who commands one vehicle; times are the caller's monotonic seconds."""

    def __init__(self, *, failsafe_window_s: float = 3.0, ground_window_s: float = 2.0) -> None:
        if not failsafe_window_s > 0:
            raise ValueError(f"failsafe_window_s must be > 0, got {failsafe_window_s}")
        if not ground_window_s > 0:
            raise ValueError(f"ground_window_s must be > 0, got {ground_window_s}")
        self.failsafe_window_s = failsafe_window_s
        self.ground_window_s = ground_window_s
        self.yielded: Yield | None = None
        """Why authority ended; None while the agent may command."""
        self.expected: frozenset[FlightMode] | None = None
        """Modes the agent asked for (None: not watching yet, before its first command)."""
        self.expect_armed = False
        """A disarm is someone else's (False before arming; after a planned landing is
        confirmed a disarm ends the flight instead)."""
        self.requested: FlightMode | None = None
        """A mode commanded and not yet reported by the vehicle."""
        self.step = "connecting"
        """What the agent is doing, for the record."""
        self.plan: list[FlightMode] = []
        """Modes still to command in the current step (the end actions), in order."""
        self.mode: FlightMode | None = None
        """The mode of the last heartbeat."""
        self.armed = False
        """Arming of the last heartbeat."""
        self.stream_stop: str | None = None
        """Why the agent's own setpoint stream stopped on a fault (a stall), if it did."""
        self.landing = False
        """The agent's end action lands (LAND, or RTL that ends in a landing)."""
        self.touchdown = False
        """The agent landed to sample and has not yet seen the disarm on the ground."""
        self.returns_to: FlightMode | None = None
        """The last mode the agent chose that PX4 returns to after a disarm."""
        self.on_ground: bool | None = None
        """The autopilot's last landed state (None: never reported)."""
        self._ground_at_s = -float("inf")
        self._disarm_at_s: float | None = None
        """A disarm during the agent's landing not yet known to be on the ground."""
        self._status = 4
        """MAV_STATE of the last heartbeat."""
        self._texts: deque[tuple[float, str]] = deque(maxlen=8)

    # -- decisions out -------------------------------------------------------------------

    @property
    def may_command(self) -> bool:
        """Whether any mode or navigation command may be sent (not while a disarm waits for
        the ground report)."""
        return self.yielded is None and self._disarm_at_s is None

    @property
    def may_stream(self) -> bool:
        """Whether a setpoint may be sent."""
        return self.may_command

    @property
    def disarm_unconfirmed(self) -> bool:
        """A disarm during the agent's landing waits for the autopilot's ground report."""
        return self.yielded is None and self._disarm_at_s is not None

    @property
    def settling(self) -> bool:
        """The agent's landing to sample is not over: the disarm on the ground not yet seen."""
        return self.yielded is None and self.touchdown

    @property
    def pending(self) -> str:
        """What the agent was doing and had not done yet."""
        parts = [self.step]
        if self.requested is not None:
            parts.append(f"{self.requested.value} commanded, not yet reported")
        later = [m.value for m in self.plan if m is not self.requested]
        if later:
            parts.append(f"never sent: {', '.join(later)}")
        return "; ".join(parts)

    # -- requests from the decision loop -------------------------------------------------

    def doing(self, step: str, plan: tuple[FlightMode, ...] = ()) -> None:
        """The agent starts a step (``plan``: the modes it will command in it, in order)."""
        self.step = step
        self.plan = list(plan)

    def request_mode(self, mode: FlightMode) -> bool:
        """The agent wants to command ``mode``: True if it may (the mode becomes expected,
        beside the one the vehicle still reports until it switches), False once yielded."""
        if self.yielded is not None:
            return False
        now = {self.mode} if self.mode is not None else set()
        self.expected = frozenset((self.expected or frozenset()) | now | {mode})
        self.requested = mode
        return True

    def mode_confirmed(self, mode: FlightMode) -> None:
        """The vehicle reports the commanded mode: only it (and where it goes by itself) is
        expected from now on."""
        if self.yielded is not None:
            return
        self.expected = frozenset({mode}) | _SUCCESSORS.get(mode, frozenset())
        if mode not in _NOT_RETURNED_TO:
            self.returns_to = mode
        if self.requested is mode:
            self.requested = None
        if self.plan and self.plan[0] is mode:
            self.plan.pop(0)

    def expect(self, modes: frozenset[FlightMode]) -> None:
        """The agent started something the vehicle does in these modes (PX4's take-off goes
        through TAKEOFF to HOLD)."""
        if self.yielded is None:
            self.expected = modes

    def armed_by_agent(self) -> None:
        """The agent armed (or took over an armed vehicle): a disarm is someone else's."""
        self.expect_armed = True
        self.touchdown = False
        self._disarm_at_s = None

    def finish(self) -> None:
        """The agent completed its last command: what the vehicle does next is not a yield."""
        if self.yielded is None:
            self.expected = None
            self.expect_armed = False
            self.requested = None
            self.plan = []
            self.step = "finished"
            self.landing = False
            self.touchdown = False
            self._disarm_at_s = None

    def touchdown_planned(self) -> None:
        """The agent lands to take a sample and takes off again (a sampling flight): the
        autopilot's disarm on the ground is expected (with PX4's return to :attr:`returns_to`),
        but the flight is not over, so every other mode still ends it."""
        if self.yielded is None:
            self.touchdown = True

    def landing_planned(self) -> None:
        """The agent's end action lands: the autopilot's disarm on the ground is expected, and
        once disarmed the flight is over (what mode a landed autopilot reports next is its
        own business)."""
        self.landing = True

    # -- events in -----------------------------------------------------------------------

    def statustext(self, st: StatusText, *, now_s: float) -> None:
        """A text from the autopilot; a failsafe text shortly after a pilot yield means the
        autopilot, not a person, made the change."""
        if not is_failsafe_text(st.text):
            return
        self._texts.append((now_s, st.text))
        y = self.yielded
        if y is not None and now_s - y.at_s <= self.failsafe_window_s:
            said = (*y.autopilot_said, st.text)
            if y.by == "pilot":
                self.yielded = replace(y, by="failsafe", autopilot_said=said, reason=y.reason
                                       .replace("by someone else", "by the autopilot"))
            else:
                self.yielded = replace(y, autopilot_said=said)

    def stream_stopped(self, reason: str) -> None:
        """The agent's own stream stopped on a fault (a stall of the decision loop): a mode
        change after it is the autopilot's offboard-loss failsafe."""
        if self.stream_stop is None:
            self.stream_stop = reason

    def ground(self, *, on_ground: bool, now_s: float) -> Yield | None:
        """The autopilot's landed state (EXTENDED_SYS_STATE, or the shell's fallback); settles
        a disarm that waited for it, or ends authority when the wait is over."""
        self.on_ground, self._ground_at_s = on_ground, now_s
        if self.yielded is not None or self._disarm_at_s is None:
            return None
        if on_ground:
            self._disarmed_on_ground()
            return None
        return self._disarm_overdue(now_s)

    def heartbeat(self, *, mode: FlightMode, armed: bool, now_s: float,
                  system_status: int = 4, custom_mode: int = -1) -> Yield | None:
        """A heartbeat from the autopilot; returns the Yield it causes (only once)."""
        self.mode, self.armed, self._status = mode, armed, system_status
        if self.yielded is not None or self.expected is None:
            return None
        mode_text = f"flight mode changed to {mode.value} (custom_mode {custom_mode})"
        if armed:
            self._disarm_at_s = None
        elif (self.landing or self.touchdown) and self.requested is None:
            # The agent's own landing: the autopilot's disarm, once it says it is down.
            if not self.landing and mode not in self._after_touchdown():
                return self._yield(mode_text, now_s, system_status)
            if self.on_ground and now_s - self._ground_at_s <= self.ground_window_s:
                self._disarmed_on_ground()
                return None
            if self._disarm_at_s is None:
                self._disarm_at_s = now_s
            return self._disarm_overdue(now_s)
        if mode not in self.expected:
            what = mode_text
        elif self.expect_armed and not armed:
            what = "vehicle disarmed"
        else:
            return None
        return self._yield(what, now_s, system_status)

    def _after_touchdown(self) -> frozenset[FlightMode]:
        """Modes a landed autopilot may report with its disarm: what the agent expected,
        and the mode PX4 returns to."""
        assert self.expected is not None
        back = frozenset({self.returns_to}) if self.returns_to is not None else frozenset()
        return self.expected | back

    def _disarmed_on_ground(self) -> None:
        self._disarm_at_s = None
        if self.landing:
            self.finish()  # landed and disarmed as planned: nothing more to command
            return
        self.expected = self._after_touchdown()
        self.touchdown = False
        self.expect_armed = False

    def _disarm_overdue(self, now_s: float) -> Yield | None:
        assert self._disarm_at_s is not None
        if now_s - self._disarm_at_s <= self.ground_window_s:
            return None
        where = ("in the air" if self.on_ground is False
                 else "before the autopilot reported it on the ground")
        self._disarm_at_s = None
        return self._yield(f"vehicle disarmed {where}", now_s, self._status)

    def _yield(self, what: str, now_s: float, system_status: int) -> Yield:
        said = tuple(t for t0, t in self._texts if now_s - t0 <= self.failsafe_window_s)
        critical = system_status in _FAILSAFE_STATES
        if said or critical or self.stream_stop is not None:
            why = [what, "by the autopilot"]
            if self.stream_stop is not None:
                why.append(f"after the agent's setpoint stream stopped ({self.stream_stop})")
            if critical:
                why.append(f"reporting MAV_STATE_{_FAILSAFE_STATES[system_status]}")
            self.yielded = Yield(by="failsafe", reason=" ".join(why), pending=self.pending,
                                 autopilot_said=said, at_s=now_s)
        else:
            self.yielded = Yield(by="pilot", reason=f"{what} by someone else",
                                 pending=self.pending, autopilot_said=(), at_s=now_s)
        return self.yielded
