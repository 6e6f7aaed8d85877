"""Four common-dialect messages PX4 sends that pymavlink's (ArduPilot-derived) dialects lack.

LINK_NODE_STATUS (8), TIME_ESTIMATE_TO_TARGET (380), EVENT (410) and CURRENT_EVENT_SEQUENCE
(411) are in the upstream MAVLink ``common.xml`` that PX4 builds with, but not in the
``ardupilotmega``/``common`` modules of pymavlink 2.4.x. Their classes are the ones of
:mod:`uav_soil.mavlink_px4` (the agent decodes with the same definitions), made from the
field lists with the CRC extra computed by the MAVLink rule (so the wire bytes are what PX4
sends), as :class:`pymavlink` message classes of :data:`sim_vehicle.mav.mavlink`'s dialect:
any dialect's encoder packs them.

:func:`register` adds them to a generated dialect's decoder table, for a receiver that wants
them decoded (tests do; the simulator only sends them).
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

from uav_soil.mavlink_px4 import MESSAGE_CLASSES

__all__ = ["CURRENT_EVENT_SEQUENCE", "EVENT", "LINK_NODE_STATUS", "PX4_EXTRA_MESSAGES",
           "TIME_ESTIMATE_TO_TARGET", "register"]

LINK_NODE_STATUS = MESSAGE_CLASSES[8]
TIME_ESTIMATE_TO_TARGET = MESSAGE_CLASSES[380]
EVENT = MESSAGE_CLASSES[410]
CURRENT_EVENT_SEQUENCE = MESSAGE_CLASSES[411]

PX4_EXTRA_MESSAGES: tuple[type[Any], ...] = (LINK_NODE_STATUS, TIME_ESTIMATE_TO_TARGET, EVENT,
                                             CURRENT_EVENT_SEQUENCE)
"""The classes, for :func:`register`."""


def register(dialect: ModuleType) -> None:
    """Teach a generated pymavlink dialect module's decoder these messages (idempotent)."""
    table: dict[int, Any] = dialect.mavlink_map
    for cls in PX4_EXTRA_MESSAGES:
        table.setdefault(int(cls.id), cls)
