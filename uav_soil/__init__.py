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
    """Register ``uav_soil/SoilSearch-v0`` with Gymnasium without importing it here: at once
    if Gymnasium is already imported, else right after it is (the command-line tools never
    import it, which saves them most of a second)."""
    import sys

    if "gymnasium" in sys.modules:
        from uav_soil.env import register_envs

        register_envs()
    else:
        from uav_soil._gym_hook import register_after_gymnasium_import

        register_after_gymnasium_import()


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
