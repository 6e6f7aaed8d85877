"""The MAVLink mission agent: ``uav-soil fly``.

A tiny public API over private modules (as aiomqtt does)::

    from uav_soil.agent import load_mission, fly_mission, FlightPlanner

The agent is the top of the packages below it (``python -m uav_soil._layers`` draws them):
:mod:`uav_soil.mission` (mission files, the field), :mod:`uav_soil.records` (what a flight
writes), :mod:`uav_soil.vehicle` (one autopilot over MAVLink), :mod:`uav_soil.flight` (the
decisions of one flight), and the view (:mod:`uav_soil.web`) and MQTT, which observe the event
stream and steer a flight through :class:`uav_soil.flight.Control`. Names are imported on first
use, so that ``uav-soil fly --help`` (or importing one private module) does not load the whole
agent: OpenCV, the search, aiohttp.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uav_soil._lazy import lazy_getattr

if TYPE_CHECKING:
    from uav_soil.agent._agent import FlightResult, fly_mission
    from uav_soil.agent._sim import SimProcess
    from uav_soil.flight import Control, Decision, FlightPlanner, plan_summary
    from uav_soil.mission import Mission, SimWorld, load_mission, parse_mission
    from uav_soil.vehicle import (
        Capture,
        ColourSegmenter,
        FlightMode,
        MavLink,
        MavlinkCamera,
        OpenCvCamera,
        Setpoint,
        SetpointStreamer,
        Vehicle,
        VehicleState,
        parse_url,
    )

__all__ = [
    "Capture",
    "ColourSegmenter",
    "Control",
    "Decision",
    "FlightMode",
    "FlightPlanner",
    "FlightResult",
    "MavLink",
    "MavlinkCamera",
    "Mission",
    "OpenCvCamera",
    "Setpoint",
    "SetpointStreamer",
    "SimProcess",
    "SimWorld",
    "Vehicle",
    "VehicleState",
    "fly_mission",
    "load_mission",
    "parse_mission",
    "parse_url",
    "plan_summary",
]

_WHERE = {
    "FlightResult": "uav_soil.agent._agent",
    "fly_mission": "uav_soil.agent._agent",
    "SimProcess": "uav_soil.agent._sim",
    **dict.fromkeys(("Control", "Decision", "FlightPlanner", "plan_summary"), "uav_soil.flight"),
    **dict.fromkeys(("Mission", "SimWorld", "load_mission", "parse_mission"), "uav_soil.mission"),
    **dict.fromkeys(("Capture", "ColourSegmenter", "FlightMode", "MavLink", "MavlinkCamera",
                     "OpenCvCamera", "Setpoint", "SetpointStreamer", "Vehicle", "VehicleState",
                     "parse_url"), "uav_soil.vehicle"),
}


__getattr__ = lazy_getattr(__name__, _WHERE)
