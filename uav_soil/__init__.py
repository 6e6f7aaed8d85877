"""uav-soil: soil-sample search by drone (Yang & Dudash, "Soil Sample Search in Partially
Observable Environments") as a science core, a Gymnasium env, a Monte Carlo campaign and a
MAVLink mission agent."""

from uav_soil.errors import (
    CommandError,
    ConfigError,
    LinkLostError,
    MapError,
    MissionError,
    PilotOverrideError,
    TelemetryError,
    UavSoilError,
    VehicleError,
)

__version__ = "0.1.0"


def _register() -> None:
    from uav_soil.env import register_envs

    register_envs()


_register()

__all__ = [
    "CommandError",
    "ConfigError",
    "LinkLostError",
    "MapError",
    "MissionError",
    "PilotOverrideError",
    "TelemetryError",
    "UavSoilError",
    "VehicleError",
    "__version__",
]
