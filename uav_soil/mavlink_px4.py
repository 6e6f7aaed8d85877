"""The MAVLink common-set messages PX4 sends that pymavlink's generated dialects lack.

None of pymavlink 2.4.50's generated dialects (``ardupilotmega``, ``all``, ``development``,
``common`` included) knows four common-set messages that PX4 sends on every link:
LINK_NODE_STATUS (8), TIME_ESTIMATE_TO_TARGET (380), EVENT (410) and CURRENT_EVENT_SEQUENCE
(411); nor the two requests of the event protocol, REQUEST_EVENT (412) and
RESPONSE_EVENT_ERROR (413). This module defines them once, with the field layout of the MAVLink
common set and the CRC extra computed from it exactly as pymavlink's generator does (so the
wire bytes are what PX4 sends), as classes of pymavlink's ``ardupilotmega`` dialect: any
encoder of it packs them.

It is shared by the agent (:mod:`uav_soil.vehicle._dialect`, which adds them to its decoder)
and the simulator (:mod:`sim_vehicle.px4_messages`, which sends them), and has no side effect:
importing it neither touches a dialect's message map nor the environment, and it imports
nothing of the agent.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator.mavcrc import x25crc

__all__ = ["EXTRA_MESSAGES", "MESSAGE_CLASSES", "Field", "crc_extra", "mavlink",
           "message_class"]

_TYPES: dict[str, tuple[str, int]] = {
    "char": ("s", 1), "int8_t": ("b", 1), "uint8_t": ("B", 1), "int16_t": ("h", 2),
    "uint16_t": ("H", 2), "int32_t": ("i", 4), "uint32_t": ("I", 4), "float": ("f", 4),
    "int64_t": ("q", 8), "uint64_t": ("Q", 8), "double": ("d", 8)}

Field = tuple[str, str, int]
"""(C type, name, array length or 0), in the order of the message definition."""

EXTRA_MESSAGES: tuple[tuple[int, str, tuple[Field, ...]], ...] = (
    (8, "LINK_NODE_STATUS", (
        ("uint64_t", "timestamp", 0), ("uint8_t", "tx_buf", 0), ("uint8_t", "rx_buf", 0),
        ("uint32_t", "tx_rate", 0), ("uint32_t", "rx_rate", 0),
        ("uint16_t", "rx_parse_err", 0), ("uint16_t", "tx_overflows", 0),
        ("uint16_t", "rx_overflows", 0), ("uint32_t", "messages_sent", 0),
        ("uint32_t", "messages_received", 0), ("uint32_t", "messages_lost", 0))),
    (380, "TIME_ESTIMATE_TO_TARGET", (
        ("int32_t", "safe_return", 0), ("int32_t", "land", 0),
        ("int32_t", "mission_next_item", 0), ("int32_t", "mission_end", 0),
        ("int32_t", "commanded_action", 0))),
    (410, "EVENT", (
        ("uint8_t", "destination_component", 0), ("uint8_t", "destination_system", 0),
        ("uint32_t", "id", 0), ("uint32_t", "event_time_boot_ms", 0),
        ("uint16_t", "sequence", 0), ("uint8_t", "log_levels", 0),
        ("uint8_t", "arguments", 40))),
    (411, "CURRENT_EVENT_SEQUENCE", (("uint16_t", "sequence", 0), ("uint8_t", "flags", 0))),
    (412, "REQUEST_EVENT", (
        ("uint8_t", "target_system", 0), ("uint8_t", "target_component", 0),
        ("uint16_t", "first_sequence", 0), ("uint16_t", "last_sequence", 0))),
    (413, "RESPONSE_EVENT_ERROR", (
        ("uint8_t", "target_system", 0), ("uint8_t", "target_component", 0),
        ("uint16_t", "sequence", 0), ("uint16_t", "sequence_oldest_available", 0),
        ("uint8_t", "reason", 0))),
)
"""Messages of the MAVLink common set that pymavlink's generated dialects lack."""


def _wire_order(fields: Sequence[Field]) -> list[Field]:
    # MAVLink 2 sends fields sorted by element size, largest first, stable.
    return sorted(fields, key=lambda f: _TYPES[f[0]][1], reverse=True)


def crc_extra(name: str, fields: Sequence[Field]) -> int:
    """The CRC extra byte of a message without extension fields (pymavlink's rule: the
    checksum of the name and the wire-ordered field types and names)."""
    crc = x25crc()
    crc.accumulate_str(name + " ")
    for ctype, fname, n in _wire_order(fields):
        crc.accumulate_str(ctype + " ")
        crc.accumulate_str(fname + " ")
        if n:
            crc.accumulate([n])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def message_class(msg_id: int, name: str, fields: Sequence[Field]) -> type[Any]:
    """A pymavlink message class with the layout of a generated one."""
    ordered = _wire_order(fields)
    fmt = "<" + "".join((f"{n}{_TYPES[t][0]}" if n else _TYPES[t][0]) for t, _, n in ordered)
    names = [f[1] for f in fields]
    ordered_names = [f[1] for f in ordered]
    arrays = {fname: n for t, fname, n in fields if n and t != "char"}

    def __init__(self: Any, *values: Any) -> None:
        mavlink.MAVLink_message.__init__(self, msg_id, name)
        self._fieldnames = names
        self._instance_field = None
        self._instance_offset = -1
        if len(values) != len(names):
            raise TypeError(f"{name} takes {len(names)} fields, got {len(values)}")
        for fname, v in zip(names, values, strict=True):
            setattr(self, fname, v)

    def pack(self: Any, mav: Any, force_mavlink1: bool = False) -> bytes:
        flat: list[Any] = []
        for fname in ordered_names:
            v = getattr(self, fname)
            if fname in arrays:
                items = list(v)[:arrays[fname]]
                flat += items + [0] * (arrays[fname] - len(items))
            else:
                flat.append(v)
        payload = struct.pack(fmt, *flat)
        return bytes(self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))

    attrs = {
        "id": msg_id, "msgname": name, "fieldnames": names,
        "ordered_fieldnames": ordered_names, "fieldtypes": [f[0] for f in fields],
        "fielddisplays_by_name": {}, "fieldenums_by_name": {}, "fieldunits_by_name": {},
        "native_format": bytearray(fmt.encode()),
        "orders": [ordered_names.index(n) for n in names],
        "lengths": [(n if n and t != "char" else 1) for t, _, n in ordered],
        "array_lengths": [n for _, _, n in ordered],
        "crc_extra": crc_extra(name, fields), "unpacker": struct.Struct(fmt),
        "instance_field": None, "instance_offset": -1, "__init__": __init__, "pack": pack}
    return type(f"MAVLink_{name.lower()}_message", (mavlink.MAVLink_message,), attrs)


MESSAGE_CLASSES: dict[int, type[Any]] = {
    msg_id: message_class(msg_id, name, fields) for msg_id, name, fields in EXTRA_MESSAGES}
"""The class of each of :data:`EXTRA_MESSAGES`, by message id (registered nowhere here)."""
