"""The MAVLink mission agent: ``uav-soil fly``.

A tiny public API over private modules (as aiomqtt does)::

    from uav_soil.agent import load_mission, fly_mission, FlightPlanner
"""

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
