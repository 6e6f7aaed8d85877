"""A sans-IO MAVLink 2 endpoint: bytes in -> events, messages out -> bytes.

No sockets, no clocks, no threads: :meth:`Endpoint.receive` takes a datagram and the address it
came from and returns :class:`Received` / :class:`Rejected` events; :meth:`Endpoint.encode`
turns a message from one of the vehicle's components into wire bytes. Each component has its
own encoder (its own sequence numbers, as on a real vehicle where the camera is a separate
device), and each peer address has its own decoder so one peer's garbage cannot corrupt
another's stream. It is built on pymavlink's generated ``MAVLink`` class with a file-like sink.

Robustness: the decoder runs with ``robust_parsing`` and every exception from it is caught
and counted; a corrupt, truncated, unknown or badly signed packet becomes a :class:`Rejected`
event, never a traceback.
"""

from __future__ import annotations

import time
from collections.abc import Hashable
from dataclasses import dataclass

from sim_vehicle.mav import Msg, mavlink

__all__ = ["Endpoint", "Received", "Rejected"]

# Messages a receiver accepts unsigned when signing is on (presence, not control).
_UNSIGNED_OK = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS})
# 10 µs units since 2015-01-01, the MAVLink signing epoch.
_SIGNING_EPOCH_S = 1420070400


class _Sink:
    """The file-like object pymavlink's encoder writes to."""

    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, b: bytes) -> None:
        self.data += b

    def take(self) -> bytes:
        out = bytes(self.data)
        self.data.clear()
        return out


@dataclass(frozen=True, slots=True)
class Received:
    """A well-formed message from a peer."""

    msg: Msg
    """The decoded pymavlink message."""
    peer: Hashable
    """Where it came from (whatever the caller passed to :meth:`Endpoint.receive`)."""


@dataclass(frozen=True, slots=True)
class Rejected:
    """Bytes that did not make a message we accept."""

    reason: str
    """Why: bad CRC, truncated, unknown id, bad signature, ..."""
    peer: Hashable
    """Where they came from."""


def _signing_timestamp() -> int:
    return int((time.time() - _SIGNING_EPOCH_S) * 100_000)


class Endpoint:
    """MAVLink 2 codec state for one system (several components, several peers)."""

    def __init__(self, *, sysid: int, compids: tuple[int, ...] = (1, 100),
                 signing_key: bytes | None = None, max_peers: int = 64) -> None:
        self.sysid = sysid
        self._signing_key = signing_key
        self._sinks: dict[int, _Sink] = {}
        self._encoders: dict[int, mavlink.MAVLink] = {}
        for compid in compids:
            self._add_encoder(compid)
        self._decoders: dict[Hashable, mavlink.MAVLink] = {}
        self._max_peers = max_peers
        self.rejected = 0
        """Packets (or garbage runs) rejected so far."""
        self.received = 0
        """Messages accepted so far."""
        self.unsigned_rejected = 0
        """Messages refused for lack of a valid signature."""

    def _add_encoder(self, compid: int) -> None:
        sink = _Sink()
        enc = mavlink.MAVLink(sink, srcSystem=self.sysid, srcComponent=compid)
        if self._signing_key is not None:
            enc.signing.secret_key = self._signing_key
            enc.signing.sign_outgoing = True
            enc.signing.link_id = 0
            enc.signing.timestamp = _signing_timestamp()
        self._sinks[compid] = sink
        self._encoders[compid] = enc

    def _decoder(self, peer: Hashable) -> mavlink.MAVLink:
        dec = self._decoders.get(peer)
        if dec is None:
            if len(self._decoders) >= self._max_peers:
                # Forget the oldest peer rather than grow without bound under spoofed sources.
                self._decoders.pop(next(iter(self._decoders)))
            dec = mavlink.MAVLink(_Sink(), srcSystem=self.sysid, srcComponent=1)
            dec.robust_parsing = True
            if self._signing_key is not None:
                dec.signing.secret_key = self._signing_key
                dec.signing.timestamp = _signing_timestamp()

                def allow_unsigned(_mav: object, msg_id: int) -> bool:
                    return msg_id in _UNSIGNED_OK
                dec.signing.allow_unsigned_callback = allow_unsigned
            self._decoders[peer] = dec
        return dec

    def receive(self, data: bytes, peer: Hashable) -> list[Received | Rejected]:
        """Decode a datagram (any number of packets, or garbage) from ``peer``."""
        dec = self._decoder(peer)
        events: list[Received | Rejected] = []
        try:
            msgs = dec.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises a zoo of errors on hostile input
            self.rejected += 1
            # A decoder in an unknown state is replaced, not trusted.
            self._decoders.pop(peer, None)
            return [Rejected(f"decoder error: {type(exc).__name__}", peer)]
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.rejected += 1
                reason = str(getattr(m, "reason", "bad data"))
                if "signature" in reason:
                    self.unsigned_rejected += 1
                events.append(Rejected(reason, peer))
            else:
                self.received += 1
                events.append(Received(m, peer))
        return events

    def encode(self, msg: Msg, compid: int = 1) -> bytes:
        """Wire bytes of ``msg`` sent by component ``compid`` of this system."""
        enc = self._encoders.get(compid)
        if enc is None:
            self._add_encoder(compid)
            enc = self._encoders[compid]
        enc.send(msg)
        return self._sinks[compid].take()
