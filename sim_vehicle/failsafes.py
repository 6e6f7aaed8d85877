"""Failsafes: offboard loss, geofence, battery - and what each does (sans-IO).

:class:`Failsafes` owns what the failsafes remember (each one's latch, the action a failsafe
delays) and is made by the :class:`~sim_vehicle.autopilot.Autopilot`, which calls
:meth:`Failsafes.check` at the start of every physics tick; :meth:`Failsafes.fire` records a
failsafe, says so in a STATUSTEXT and acts, through the autopilot's public interface. The
offboard-loss timeout is judged in *wall* time, as real autopilots do.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING

from sim_vehicle.flavours import Mode
from sim_vehicle.mav import mavlink

if TYPE_CHECKING:
    from sim_vehicle.autopilot import Autopilot

__all__ = ["Action", "Failsafes", "fence_action", "obl_action", "px4_action"]

M = mavlink


class Action(enum.Enum):
    """What a failsafe does."""

    NONE = "none"
    WARN = "warn"
    HOLD = "hold"
    RTL = "rtl"
    LAND = "land"
    TERMINATE = "terminate"


def px4_action(code: float) -> Action:
    return {0: Action.NONE, 1: Action.WARN, 2: Action.HOLD, 3: Action.RTL,
            4: Action.TERMINATE, 5: Action.LAND}.get(int(code), Action.RTL)

def fence_action(ap: Autopilot) -> Action:
    if ap.flavour.name == "px4":
        return px4_action(ap.p("gf_action", 3))
    return {0: Action.WARN, 1: Action.RTL, 2: Action.LAND, 3: Action.RTL, 4: Action.HOLD,
            5: Action.RTL}.get(int(ap.p("apm_fence_action", 1)), Action.RTL)

def obl_action(ap: Autopilot) -> Action:
    code = int(ap.p("obl_action", 3))
    return {3: Action.RTL, 4: Action.LAND}.get(code, Action.HOLD)


class Failsafes:
    """What the failsafes remember between ticks."""

    def __init__(self) -> None:
        self.pending: tuple[Action, float, str] | None = None
        """A failsafe's later action: (action, sim time due, reason)."""
        self.fence_latched = False
        """The geofence failsafe fired and the vehicle is still outside."""
        self.bat_low_latched = False
        """The low-battery failsafe fired (once per arming)."""
        self.bat_crit_latched = False
        """The critical-battery failsafe fired (once per arming)."""

    def armed(self) -> None:
        """A new arming: each battery failsafe may fire once more."""
        self.bat_low_latched = self.bat_crit_latched = False

    def cancel(self) -> None:
        """A mode change drops the action a failsafe delayed."""
        self.pending = None

    def fire(self, ap: Autopilot, action: Action, reason: str) -> None:
        """Record failsafe ``reason``, say so, and act."""
        ap.counters.failsafes.append(reason)
        ap.text(M.MAV_SEVERITY_CRITICAL, f"Failsafe: {reason}, {action.value}")
        if action in (Action.NONE, Action.WARN):
            return
        if action == Action.TERMINATE:
            ap.armed = False
        elif action == Action.HOLD:
            ap.set_mode(Mode.HOLD)
        elif action == Action.RTL:
            ap.set_mode(Mode.RTL if ap.in_air else Mode.LAND)
        elif action == Action.LAND:
            ap.set_mode(Mode.LAND)
        ap.outbox.append(ap.heartbeat())

    def check(self, ap: Autopilot) -> None:
        """The failsafes of one tick of an armed vehicle."""
        if not ap.armed:
            return
        s = ap.state
        now = ap.clock.time_s
        # Offboard setpoint loss, judged in WALL time (NOTES: at 20x, 20 Hz looks like 1 Hz).
        if ap.mode == Mode.OFFBOARD and ap.flavour.name == "px4":
            sp = ap.setpoint
            if sp is None or ap.wall.now() - sp.wall_s > ap.p("of_loss_t_s", 1.0):
                self.fire(ap, Action.HOLD, "offboard_loss")
                self.pending = (obl_action(ap), now + ap.p("fail_act_t_s", 2.0),
                                "offboard_loss")
        if self.pending is not None and now >= self.pending[1]:
            action, _, reason = self.pending
            self.pending = None
            if action != Action.HOLD:
                ap.text(M.MAV_SEVERITY_WARNING, f"{reason}: {action.value}")
                if action == Action.RTL:
                    ap.set_mode(Mode.RTL if ap.in_air else Mode.LAND)
                elif action == Action.LAND:
                    ap.set_mode(Mode.LAND)
                ap.outbox.append(ap.heartbeat())
        # Geofence: the uploaded polygons (else the world's box plus margin), and the height
        # limit.
        enabled = ap.p("fence_enable", 1.0) >= 0.5
        inside = ap.fence.inside(*s.pos_ned_m, ap.fence_alt_m)
        if inside:
            self.fence_latched = False
        elif enabled and not self.fence_latched and ap.in_air:
            self.fence_latched = True
            self.fire(ap, fence_action(ap), "geofence")
        # Battery: low -> RTL, critical -> land, each once.
        if ap.in_air:
            if s.battery_frac <= ap.p("bat_crit_frac", 0.07) and not self.bat_crit_latched:
                self.bat_crit_latched = self.bat_low_latched = True
                self.fire(ap, Action.LAND, "battery_critical")
            elif s.battery_frac <= ap.p("bat_low_frac", 0.15) and not self.bat_low_latched:
                self.bat_low_latched = True
                if ap.mode != Mode.LAND:
                    self.fire(ap, Action.RTL, "battery_low")
