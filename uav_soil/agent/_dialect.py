"""The agent's MAVLink dialect: ArduPilot's and PX4's messages in one codec.

pymavlink's generated ``ardupilotmega`` dialect holds the common set and ArduPilot's own
messages (EKF_STATUS_REPORT and the like). None of pymavlink 2.4.50's generated dialects
(``all``, ``development``, ``common`` included) knows four common-set messages that PX4
sends on every link: LINK_NODE_STATUS (8), TIME_ESTIMATE_TO_TARGET (380), EVENT (410) and
CURRENT_EVENT_SEQUENCE (411); a decoder without them reports them as unknown. This module
adds those four and the two of the event protocol's requests (REQUEST_EVENT 412,
RESPONSE_EVENT_ERROR 413) to ``ardupilotmega``'s message map, with the field layout of the
MAVLink common set and the CRC extra computed from it exactly as pymavlink's generator does.
Ids already in the map are never replaced, so a future pymavlink that knows them wins.

PX4 gives refusal reasons (arming denied, mode refused) through EVENT; its arguments are
typed by metadata the autopilot publishes elsewhere, so :func:`describe_event` reports the
event id, its component namespace, log levels and raw arguments.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator.mavcrc import x25crc

__all__ = ["EXTRA_MESSAGES", "crc_extra", "describe_event", "mavlink", "message_class"]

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


def message_class(msg_id: int, name: str, fields: Sequence[Field]) -> type:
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
    cls = type(f"MAVLink_{name.lower()}_message", (mavlink.MAVLink_message,), attrs)
    return cls


def _register() -> None:
    for msg_id, name, fields in EXTRA_MESSAGES:
        if msg_id in mavlink.mavlink_map:
            continue
        cls = message_class(msg_id, name, fields)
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
