"""One flight's decisions: the take-off check, the search loop with the one policy,
the sampling tour, the moves inside the field, and the Control protocol by which
the view and MQTT steer a flight.

Names are imported on first use (as :mod:`uav_soil.agent` does), so that
importing one module of the package loads no more than it needs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uav_soil._lazy import lazy_getattr

if TYPE_CHECKING:
    from uav_soil.flight._flight import Control
    from uav_soil.flight._planner import Decision, FlightPlanner, plan_summary
    from uav_soil.flight._takeoff import TakeoffPoint, check_takeoff_point

__all__ = [
    "Control",
    "Decision",
    "FlightPlanner",
    "TakeoffPoint",
    "check_takeoff_point",
    "plan_summary",
]

_WHERE = {
    "Control": "_flight",
    "Decision": "_planner",
    "FlightPlanner": "_planner",
    "plan_summary": "_planner",
    "TakeoffPoint": "_takeoff",
    "check_takeoff_point": "_takeoff",
}


__getattr__ = lazy_getattr(__name__, _WHERE)
