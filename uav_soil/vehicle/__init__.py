"""One autopilot over MAVLink: the link, the dialect, the flight modes, telemetry,
the authority core (who may command), the setpoint stream, the fence protocol and
the camera protocol, around sans-IO cores.

Names are imported on first use (as :mod:`uav_soil.agent` does), so that
importing one module of the package loads no more than it needs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uav_soil._lazy import lazy_getattr

if TYPE_CHECKING:
    from uav_soil.vehicle._camera import ColourSegmenter, MavlinkCamera, OpenCvCamera
    from uav_soil.vehicle._link import MavLink, parse_url
    from uav_soil.vehicle._stream import SetpointStreamer
    from uav_soil.vehicle._targets import Capture, Setpoint
    from uav_soil.vehicle._vehicle import FlightMode, Vehicle, VehicleState

__all__ = [
    "Capture",
    "ColourSegmenter",
    "FlightMode",
    "MavLink",
    "MavlinkCamera",
    "OpenCvCamera",
    "Setpoint",
    "SetpointStreamer",
    "Vehicle",
    "VehicleState",
    "parse_url",
]

_WHERE = {
    "FlightMode": "_vehicle",
    "Vehicle": "_vehicle",
    "VehicleState": "_vehicle",
    "MavLink": "_link",
    "parse_url": "_link",
    "Capture": "_targets",
    "Setpoint": "_targets",
    "ColourSegmenter": "_camera",
    "MavlinkCamera": "_camera",
    "OpenCvCamera": "_camera",
    "SetpointStreamer": "_stream",
}


__getattr__ = lazy_getattr(__name__, _WHERE)
