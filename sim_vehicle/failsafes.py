"""Failsafes: offboard loss, geofence, battery - and what each does (sans-IO).

Split from :mod:`sim_vehicle.autopilot`. :func:`check` runs at the start of every physics tick
of an armed vehicle; :func:`fire` records a failsafe, says so in a STATUSTEXT and acts. The
offboard-loss timeout is judged in *wall* time, as real autopilots do.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING

from sim_vehicle.flavours import Mode
from sim_vehicle.mav import mavlink

if TYPE_CHECKING:
    from sim_vehicle.autopilot import Autopilot

__all__ = ["Action", "check", "fence_action", "fire", "obl_action", "px4_action"]

M = mavlink


class Action(enum.Enum):
    """What a failsafe does."""

    NONE = "none"
    WARN = "warn"
    HOLD = "hold"
    RTL = "rtl"
    LAND = "land"
    TERMINATE = "terminate"


def fire(ap: Autopilot, action: Action, reason: str) -> None:
    ap.counters.failsafes.append(reason)
    ap._text(M.MAV_SEVERITY_CRITICAL, f"Failsafe: {reason}, {action.value}")
    if action in (Action.NONE, Action.WARN):
        return
    if action == Action.TERMINATE:
        ap.armed = False
    elif action == Action.HOLD:
        ap._set_mode(Mode.HOLD)
    elif action == Action.RTL:
        ap._set_mode(Mode.RTL if ap.in_air else Mode.LAND)
    elif action == Action.LAND:
        ap._set_mode(Mode.LAND)
    ap.outbox.append(ap.heartbeat())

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

def check(ap: Autopilot) -> None:
    if not ap.armed:
        return
    s = ap.state
    now = ap.clock.time_s
    # Offboard setpoint loss, judged in WALL time (NOTES: at 20x, 20 Hz looks like 1 Hz).
    if ap.mode == Mode.OFFBOARD and ap.flavour.name == "px4":
        sp = ap.setpoint
        if sp is None or ap.wall.now() - sp.wall_s > ap.p("of_loss_t_s", 1.0):
            fire(ap, Action.HOLD, "offboard_loss")
            ap._pending = (obl_action(ap), now + ap.p("fail_act_t_s", 2.0),
                             "offboard_loss")
    if ap._pending is not None and now >= ap._pending[1]:
        action, _, reason = ap._pending
        ap._pending = None
        if action != Action.HOLD:
            ap._text(M.MAV_SEVERITY_WARNING, f"{reason}: {action.value}")
            if action == Action.RTL:
                ap._set_mode(Mode.RTL if ap.in_air else Mode.LAND)
            elif action == Action.LAND:
                ap._set_mode(Mode.LAND)
            ap.outbox.append(ap.heartbeat())
    # Geofence: the uploaded polygons (else the world's box plus margin), and the height limit.
    enabled = ap.p("fence_enable", 1.0) >= 0.5
    inside = ap.fence.inside(*s.pos_ned_m, ap.fence_alt_m)
    if inside:
        ap._fence_latched = False
    elif enabled and not ap._fence_latched and ap.in_air:
        ap._fence_latched = True
        fire(ap, fence_action(ap), "geofence")
    # Battery: low -> RTL, critical -> land, each once.
    if ap.in_air:
        if s.battery_frac <= ap.p("bat_crit_frac", 0.07) and not ap._bat_crit_latched:
            ap._bat_crit_latched = ap._bat_low_latched = True
            fire(ap, Action.LAND, "battery_critical")
        elif s.battery_frac <= ap.p("bat_low_frac", 0.15) and not ap._bat_low_latched:
            ap._bat_low_latched = True
            if ap.mode != Mode.LAND:
                fire(ap, Action.RTL, "battery_low")
