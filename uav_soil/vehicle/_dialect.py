"""The agent's MAVLink dialect: ArduPilot's and PX4's messages in one codec.

pymavlink's generated ``ardupilotmega`` dialect holds the common set and ArduPilot's own
messages (EKF_STATUS_REPORT and the like). None of pymavlink 2.4.50's generated dialects
(``all``, ``development``, ``common`` included) knows four common-set messages that PX4
sends on every link: LINK_NODE_STATUS (8), TIME_ESTIMATE_TO_TARGET (380), EVENT (410) and
CURRENT_EVENT_SEQUENCE (411); a decoder without them reports them as unknown. This module
adds those four and the two of the event protocol's requests (REQUEST_EVENT 412,
RESPONSE_EVENT_ERROR 413) to ``ardupilotmega``'s message map; their definitions (field
layout of the MAVLink common set, CRC extra computed from it exactly as pymavlink's generator
does) are :mod:`uav_soil.mavlink_px4`'s, which the simulator sends too. Ids already in the
map are never replaced, so a future pymavlink that knows them wins.

PX4 gives refusal reasons (arming denied, mode refused) through EVENT; its arguments are
typed by metadata the autopilot publishes elsewhere, so :func:`describe_event` reports the
event id, its component namespace, log levels and raw arguments.
"""

from __future__ import annotations

import os
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from uav_soil.mavlink_px4 import EXTRA_MESSAGES, MESSAGE_CLASSES, crc_extra, mavlink, message_class

__all__ = ["EXTRA_MESSAGES", "crc_extra", "describe_event", "mavlink", "message_class"]


def _register() -> None:
    for msg_id, name, _ in EXTRA_MESSAGES:
        if msg_id in mavlink.mavlink_map:
            continue
        cls = MESSAGE_CLASSES[msg_id]
        mavlink.mavlink_map[msg_id] = cls
        setattr(mavlink, f"MAVLINK_MSG_ID_{name}", msg_id)
        setattr(mavlink, cls.__name__, cls)


_register()

_LEVELS = ("emergency", "alert", "critical", "error", "warning", "notice", "info", "debug",
           "protocol", "disabled")


def describe_event(m: Any) -> dict[str, Any]:
    """The record of a PX4 EVENT: the 32-bit id (its top byte is the component namespace,
    the rest the event within it), the external and internal log levels, the sequence and
    the arguments as hex (their types live in the autopilot's event metadata)."""
    levels = int(m.log_levels)
    args = bytes(int(b) & 0xFF for b in m.arguments).rstrip(b"\0")
    ext, internal = levels & 0x0F, levels >> 4
    return {"id": int(m.id), "id_hex": f"0x{int(m.id):08x}", "namespace": int(m.id) >> 24,
            "sub_id": int(m.id) & 0xFFFFFF, "sequence": int(m.sequence),
            "level": _LEVELS[ext] if ext < len(_LEVELS) else str(ext),
            "internal_level": (_LEVELS[internal] if internal < len(_LEVELS)
                               else str(internal)),
            "event_time_boot_ms": int(m.event_time_boot_ms), "arguments_hex": args.hex()}
