"""Four common-dialect messages PX4 sends that pymavlink's (ArduPilot-derived) dialects lack.

LINK_NODE_STATUS (8), TIME_ESTIMATE_TO_TARGET (380), EVENT (410) and CURRENT_EVENT_SEQUENCE
(411) are in the upstream MAVLink ``common.xml`` that PX4 builds with, but not in the
``ardupilotmega``/``common`` modules of pymavlink 2.4.x. Their classes are made here from the
field lists, with the CRC extra computed by the MAVLink rule (so the wire bytes are what PX4
sends), as :class:`pymavlink` message classes: any dialect's encoder packs them.

:func:`register` adds them to a generated dialect's decoder table, for a receiver that wants
them decoded (tests do; the simulator only sends them).
"""

from __future__ import annotations

import struct
from types import ModuleType
from typing import Any

from pymavlink.generator.mavcrc import x25crc

from sim_vehicle.mav import mavlink

__all__ = ["CURRENT_EVENT_SEQUENCE", "EVENT", "LINK_NODE_STATUS", "PX4_EXTRA_MESSAGES",
           "TIME_ESTIMATE_TO_TARGET", "register"]

_SIZES = {"uint64_t": 8, "int64_t": 8, "double": 8, "uint32_t": 4, "int32_t": 4, "float": 4,
          "uint16_t": 2, "int16_t": 2, "uint8_t": 1, "int8_t": 1, "char": 1}
_FORMATS = {"uint64_t": "Q", "int64_t": "q", "double": "d", "uint32_t": "I", "int32_t": "i",
            "float": "f", "uint16_t": "H", "int16_t": "h", "uint8_t": "B", "int8_t": "b",
            "char": "c"}


def _crc_extra(name: str, wire: list[tuple[str, str, int]]) -> int:
    crc = x25crc((name + " ").encode())
    for ftype, fname, alen in wire:
        crc.accumulate_str(ftype + " ")
        crc.accumulate_str(fname + " ")
        if alen:
            crc.accumulate([alen])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def _define(msg_id: int, name: str, fields: list[tuple[str, str]]) -> type[Any]:
    """A pymavlink message class from (type, name) fields in XML order (no extensions)."""
    parsed: list[tuple[str, str, int]] = []
    for ftype, fname in fields:
        base, _, rest = ftype.partition("[")
        parsed.append((base, fname, int(rest.rstrip("]")) if rest else 0))
    # MAVLink 2 wire order: by element size, largest first, stable within a size.
    wire = sorted(parsed, key=lambda f: -_SIZES[f[0]])
    fmt = "<" + "".join(f"{a}{_FORMATS[t]}" if a else _FORMATS[t] for t, _, a in wire)
    fieldnames = [f[1] for f in parsed]
    ordered = [f[1] for f in wire]
    crc = _crc_extra(name, wire)
    unpacker = struct.Struct(fmt)
    arrays = {f[1]: f[2] for f in parsed if f[2]}

    def __init__(self: Any, *args: Any) -> None:
        mavlink.MAVLink_message.__init__(self, msg_id, name)
        self._fieldnames = fieldnames
        self._instance_field = None
        self._instance_offset = -1
        if len(args) != len(fieldnames):
            raise TypeError(f"{name} takes {len(fieldnames)} fields, got {len(args)}")
        for fname, value in zip(fieldnames, args, strict=True):
            setattr(self, fname, value)

    def pack(self: Any, mav: Any, force_mavlink1: bool = False) -> bytes:
        values: list[Any] = []
        for fname in ordered:
            v = getattr(self, fname)
            if fname in arrays:
                values.extend(list(v) + [0] * (arrays[fname] - len(v)))
            else:
                values.append(v)
        return bytes(self._pack(mav, crc, unpacker.pack(*values),
                                force_mavlink1=force_mavlink1))

    attrs = {
        "id": msg_id, "msgname": name, "fieldnames": fieldnames, "ordered_fieldnames": ordered,
        "fieldtypes": [f[0] for f in parsed], "fielddisplays_by_name": {},
        "fieldenums_by_name": {}, "fieldunits_by_name": {},
        "native_format": bytearray(fmt.encode()),
        "orders": [ordered.index(f) for f in fieldnames],
        "lengths": [a or 1 for _, _, a in wire], "array_lengths": [a for _, _, a in wire],
        "crc_extra": crc, "unpacker": unpacker, "instance_field": None, "instance_offset": -1,
        "__init__": __init__, "pack": pack,
    }
    return type(f"MAVLink_{name.lower()}_message", (mavlink.MAVLink_message,), attrs)


LINK_NODE_STATUS = _define(8, "LINK_NODE_STATUS", [
    ("uint64_t", "timestamp"), ("uint8_t", "tx_buf"), ("uint8_t", "rx_buf"),
    ("uint32_t", "tx_rate"), ("uint32_t", "rx_rate"), ("uint16_t", "rx_parse_err"),
    ("uint16_t", "tx_overflows"), ("uint16_t", "rx_overflows"), ("uint32_t", "messages_sent"),
    ("uint32_t", "messages_received"), ("uint32_t", "messages_lost")])
TIME_ESTIMATE_TO_TARGET = _define(380, "TIME_ESTIMATE_TO_TARGET", [
    ("int32_t", "safe_return"), ("int32_t", "land"), ("int32_t", "mission_next_item"),
    ("int32_t", "mission_end"), ("int32_t", "commanded_action")])
EVENT = _define(410, "EVENT", [
    ("uint8_t", "destination_component"), ("uint8_t", "destination_system"),
    ("uint32_t", "id"), ("uint32_t", "event_time_boot_ms"), ("uint16_t", "sequence"),
    ("uint8_t", "log_levels"), ("uint8_t[40]", "arguments")])
CURRENT_EVENT_SEQUENCE = _define(411, "CURRENT_EVENT_SEQUENCE", [
    ("uint16_t", "sequence"), ("uint8_t", "flags")])

PX4_EXTRA_MESSAGES: tuple[type[Any], ...] = (LINK_NODE_STATUS, TIME_ESTIMATE_TO_TARGET, EVENT,
                                             CURRENT_EVENT_SEQUENCE)
"""The classes, for :func:`register`."""


def register(dialect: ModuleType) -> None:
    """Teach a generated pymavlink dialect module's decoder these messages (idempotent)."""
    table: dict[int, Any] = dialect.mavlink_map
    for cls in PX4_EXTRA_MESSAGES:
        table.setdefault(int(cls.id), cls)
