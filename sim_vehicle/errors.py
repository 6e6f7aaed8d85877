"""The one exception tree of :mod:`sim_vehicle`.

Every error this package raises on purpose is a :class:`SimVehicleError`. Errors from the
science core (:mod:`uav_soil.errors`) and the OS are translated at the boundary that calls them
with ``raise OurError(...) from exc``::

    SimVehicleError
    ├── ConfigError        a bad flag, argument or configuration value (also a ValueError)
    ├── WorldError         the world cannot be built (unreadable map, bad home position)
    └── LinkError          a socket cannot be opened, or a --out/--follow address is malformed

Bad *input on the wire* (corrupt packets, NaN setpoints, unknown commands) is never an
exception: it gets a safe action (ignore, deny) and is counted in the vehicle's counters.
"""

from __future__ import annotations

__all__ = ["ConfigError", "LinkError", "SimVehicleError", "WorldError"]


class SimVehicleError(Exception):
    """Base of every error raised on purpose by sim_vehicle."""


class ConfigError(SimVehicleError, ValueError):
    """A bad flag, argument or configuration value."""


class WorldError(SimVehicleError):
    """The world (soil map, home position, camera model) cannot be built."""


class LinkError(SimVehicleError):
    """A socket cannot be opened or a link address is malformed."""
