"""The one exception tree of :mod:`uav_soil`.

Every error this package raises on purpose is a :class:`UavSoilError`; third-party errors
(OpenCV, MAVSDK, aiomqtt, TOML) are translated at the boundary that calls them, with
``raise OurError(...) from exc`` so the cause stays visible::

    UavSoilError
    ├── ConfigError          a bad argument or configuration value (also a ValueError)
    │   └── MissionError     a malformed mission file; names the file and the field
    ├── MapError             a soil map that cannot be read or is not a usable mask
    ├── VehicleError         the vehicle or its link failed (exit code 3)
    │   ├── LinkLostError    no heartbeat within the configured time
    │   ├── CommandError     a command was refused or not acknowledged in time
    │   ├── VehicleFailsafeError  the autopilot's own failsafe took over
    │   ├── StallError       the agent's decision loop stalled; its stream stopped
    │   ├── UnknownStateError  a position or height needed for a move is not known
    │   └── FenceError       a fence upload was refused, timed out or read back different
    ├── PilotOverrideError   someone else took control of the vehicle (exit code 4)
    └── TelemetryError       the MQTT side failed (never fatal to a flight)

Any other exception is a bug: the commands report it in one line and exit with
:data:`EXIT_INTERNAL` (70, sysexits.h's EX_SOFTWARE), never with 1, which means "not found".
"""

from __future__ import annotations

__all__ = [
    "EXIT_INTERNAL",
    "CommandError",
    "ConfigError",
    "FenceError",
    "LinkLostError",
    "MapError",
    "MissionError",
    "PilotOverrideError",
    "StallError",
    "TelemetryError",
    "UavSoilError",
    "UnknownStateError",
    "VehicleError",
    "VehicleFailsafeError",
]

EXIT_INTERNAL = 70
"""Exit code of an unexpected exception (a bug): 0, 1, 2, 3, 4 and 130 mean something else."""


class UavSoilError(Exception):
    """Base of every error raised on purpose by uav_soil."""


class ConfigError(UavSoilError, ValueError):
    """A bad argument or configuration value."""


class MissionError(ConfigError):
    """A malformed mission file. The message names the file and the field."""

    def __init__(self, path: str, field: str, message: str) -> None:
        self.path = path
        self.field = field
        super().__init__(f"{path}: {field}: {message}")


class MapError(UavSoilError):
    """A soil map that cannot be read or is not a usable mask."""


class VehicleError(UavSoilError):
    """The vehicle or its link failed."""


class LinkLostError(VehicleError):
    """No heartbeat from the vehicle within the configured time."""


class CommandError(VehicleError):
    """A vehicle command was refused or not acknowledged in time."""


class FenceError(VehicleError):
    """A fence upload was refused, timed out, or the fence read back is not the one sent."""


class PilotOverrideError(UavSoilError):
    """Someone else (pilot, ground station) changed the flight mode."""


class TelemetryError(UavSoilError):
    """The MQTT telemetry side failed."""


class VehicleFailsafeError(VehicleError):
    """The autopilot's own failsafe took over the vehicle (exit code 3, not a pilot)."""


class StallError(VehicleError):
    """The agent's decision loop fell silent; its setpoint stream stopped."""


class UnknownStateError(VehicleError):
    """A state the next move depends on (position, height) is not known: nothing moves."""
