"""The MAVLink mission agent: ``uav-soil fly``.

A tiny public API over private modules (as aiomqtt does)::

    from uav_soil.agent import load_mission, fly_mission, FlightPlanner

Names are imported on first use, so that ``uav-soil fly --help`` (or importing one private
module) does not load the whole agent: OpenCV, the search, aiohttp.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from uav_soil.agent._agent import Control, FlightResult, fly_mission
    from uav_soil.agent._camera import ColourSegmenter, MavlinkCamera, OpenCvCamera
    from uav_soil.agent._link import MavLink, parse_url
    from uav_soil.agent._mission import Mission, load_mission, parse_mission
    from uav_soil.agent._planner import Capture, Decision, FlightPlanner, Setpoint, plan_summary
    from uav_soil.agent._sim import SimProcess, SimWorld
    from uav_soil.agent._vehicle import FlightMode, SetpointStreamer, Vehicle, VehicleState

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
    "Capture": "_planner",
    "ColourSegmenter": "_camera",
    "Control": "_agent",
    "Decision": "_planner",
    "FlightMode": "_vehicle",
    "FlightPlanner": "_planner",
    "FlightResult": "_agent",
    "MavLink": "_link",
    "MavlinkCamera": "_camera",
    "Mission": "_mission",
    "OpenCvCamera": "_camera",
    "Setpoint": "_planner",
    "SetpointStreamer": "_vehicle",
    "SimProcess": "_sim",
    "SimWorld": "_sim",
    "Vehicle": "_vehicle",
    "VehicleState": "_vehicle",
    "fly_mission": "_agent",
    "load_mission": "_mission",
    "parse_mission": "_mission",
    "parse_url": "_link",
    "plan_summary": "_planner",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"uav_soil.agent.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'uav_soil.agent' has no attribute {name!r}")
