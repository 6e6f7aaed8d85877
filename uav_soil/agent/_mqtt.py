"""MQTT side of the agent (aiomqtt): telemetry, state, steps, found; commands in.

Publishing never blocks flight: the flight side only appends to a bounded deque (the oldest
message is dropped when it is full, and counted); one publisher task drains it while
connected. The connection is re-established with jittered exponential backoff. Topics and
payloads: docs/mqtt.md. aiomqtt errors are translated here and never reach the flight.

Retained state a subscriber can believe: the first connection of a flight deletes the last
flight's retained ``state`` and ``found`` (an empty retained payload) and replaces ``status``
with ``running``; every (re)connection publishes the newest value of each retained topic (a
restarted broker has lost them) and ``online = true``; a clean exit publishes ``online =
false`` as the will does on a crash. How the broker fared (connected or not, messages
published, dropped, never sent) is :meth:`MqttBridge.report`, in summary.json and the end
report, and :meth:`MqttBridge.status_text` on the live status line.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import random
import time
from collections import deque
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from uav_soil.errors import ConfigError
from uav_soil.records._events import EventLog, json_safe

if TYPE_CHECKING:
    from uav_soil.flight._flight import Control
    from uav_soil.vehicle._vehicle import Vehicle

__all__ = ["MqttBridge", "parse_mqtt_url"]

_RETAINED = frozenset({"state", "found", "status", "online"})
_PER_FLIGHT = ("state", "found")
"""Retained topics deleted at a flight's first connection unless it has set them already
(``status`` is replaced by ``running`` instead)."""


def parse_mqtt_url(url: str) -> tuple[str, int, str | None, str | None]:
    """``mqtt://[user:pass@]host[:port]`` → (host, port, user, password)."""
    parts = urlsplit(url)
    if parts.scheme not in ("mqtt", "tcp"):
        raise ConfigError(f"--mqtt {url!r}: use mqtt://HOST[:PORT]")
    try:
        port = parts.port or 1883
    except ValueError as exc:
        raise ConfigError(f"--mqtt {url!r}: bad port") from exc
    if not parts.hostname:
        raise ConfigError(f"--mqtt {url!r}: needs a host")
    return parts.hostname, port, parts.username, parts.password


class MqttBridge:
    """An async context manager; ``telemetry_loop`` runs in the agent's TaskGroup."""

    def __init__(self, url: str, vehicle_name: str, events: EventLog, vehicle: Vehicle | None,
                 control: Control, *, queue_size: int = 1000, telemetry_hz: float = 4.0,
                 backoff_min_s: float = 0.2, backoff_max_s: float = 10.0,
                 seed: int | None = None) -> None:
        self.host, self.port, self.user, self.password = parse_mqtt_url(url)
        self.prefix = f"uav-soil/{vehicle_name}"
        self.events = events
        self.vehicle = vehicle
        self.control = control
        self.telemetry_period_s = 1.0 / telemetry_hz
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self._rng = random.Random(seed)
        self._queue: deque[tuple[str, bytes, int, bool]] = deque(maxlen=queue_size)
        self._wake = asyncio.Event()
        self.dropped = 0
        """Messages dropped because the queue was full (oldest first)."""
        self.published = 0
        """Messages the broker acknowledged (QoS 1) or that were written (QoS 0)."""
        self.connects = 0
        """Successful connections."""
        self.failures = 0
        """Connection attempts that failed and connections that were lost."""
        self.last_error: str | None = None
        """The last connection error, as aiomqtt or the OS worded it."""
        self.commands: list[str] = []
        self.connected = False
        self._latest: dict[str, bytes] = {}
        """The newest payload of each retained topic this flight has published."""
        self._cleared = False
        self._closed_unsent: int | None = None
        self._task: asyncio.Task[None] | None = None
        self._tg: asyncio.TaskGroup | None = None

    # -- flight side (never blocks) ---------------------------------------------------------

    def publish(self, sub: str, payload: Any, *, qos: int = 0, retain: bool | None = None
                ) -> None:
        data = json.dumps(json_safe(payload)).encode()
        retained = sub in _RETAINED if retain is None else retain
        topic = f"{self.prefix}/{sub}"
        if retained:
            self._latest[topic] = data
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1
        self._queue.append((topic, data, qos, retained))
        self._wake.set()

    # -- how the broker fared -------------------------------------------------------------------

    @property
    def broker(self) -> str:
        return f"{self.host}:{self.port}"

    def status_text(self) -> str:
        """A few characters for the live status line: ``mqtt ok`` or ``mqtt DOWN …``."""
        lost = self.dropped
        if self.connected:
            return "mqtt ok" + (f" ({lost} dropped)" if lost else "")
        return (f"mqtt DOWN{'' if self.connects else ' (never connected)'} "
                f"{len(self._queue)} queued {lost} dropped")

    def report(self) -> dict[str, Any]:
        """Broker trouble for summary.json: connected or not, messages dropped or unsent."""
        unsent = len(self._queue) if self._closed_unsent is None else self._closed_unsent
        if self.connects == 0:
            text = (f"{self.broker}: NEVER connected ({self.failures} attempts"
                    + (f", last error: {self.last_error}" if self.last_error else "")
                    + f"); {self.dropped + unsent} messages not delivered")
        else:
            text = (f"{self.broker}: connected {self.connects}x, {self.failures} failed or lost "
                    f"connections; {self.published} published, {self.dropped} dropped (queue "
                    f"full), {unsent} unsent at exit"
                    + (f"; last error: {self.last_error}" if self.failures else ""))
        return {"broker": self.broker, "ever_connected": self.connects > 0,
                "connected_at_exit": self.connected, "connects": self.connects,
                "failures": self.failures, "last_error": self.last_error,
                "published": self.published, "dropped": self.dropped, "unsent": unsent,
                "text": text}

    def _on_event(self, rec: dict[str, Any]) -> None:
        kind = rec.get("event")
        if kind == "state":
            self.publish("state", rec, qos=1)
        elif kind == "step":
            self.publish("step", rec, qos=1)
            if rec.get("found"):
                self.publish("found", rec, qos=1)
        elif kind == "end":
            self.publish("status", rec, qos=1)
        else:
            self.publish("event", rec)

    async def telemetry_loop(self) -> None:
        while True:
            v = self.vehicle
            if v is not None:
                tel = v.tel.as_dict()
                tel.update(t_wall=time.time(), state=v.state.value, mqtt_dropped=self.dropped)
                self.publish("telemetry", tel)
            await asyncio.sleep(self.telemetry_period_s)

    # -- network side -------------------------------------------------------------------------

    async def __aenter__(self) -> MqttBridge:
        self.publish("status", {"event": "start", "status": "running", "t_wall": time.time()},
                     qos=1)
        self.events.subscribe(self._on_event)
        self._tg = asyncio.TaskGroup()
        await self._tg.__aenter__()
        self._task = self._tg.create_task(self._run(), name="mqtt-connection")
        return self

    async def __aexit__(self, *exc: object) -> None:
        # A clean exit says so (the broker sends the will only when the connection dies);
        # give it and the final state/status a moment to go out, then stop (bounded).
        self.publish("online", False, qos=1)
        end = time.monotonic() + 2.0
        while self._queue and self.connected and time.monotonic() < end:
            await asyncio.sleep(0.05)
        self._closed_unsent = len(self._queue)
        if self._task is not None:
            self._task.cancel()
        assert self._tg is not None
        with contextlib.suppress(asyncio.CancelledError):
            await self._tg.__aexit__(None, None, None)

    async def _run(self) -> None:
        import aiomqtt

        attempt = 0
        while True:
            try:
                will = aiomqtt.Will(f"{self.prefix}/online", b"false", qos=1, retain=True)
                async with aiomqtt.Client(self.host, self.port, username=self.user,
                                          password=self.password, will=will, keepalive=10,
                                          timeout=5.0) as client:
                    await self._handshake(client)
                    attempt = 0
                    async with asyncio.TaskGroup() as tg:
                        tg.create_task(self._publisher(client), name="mqtt-publisher")
                        tg.create_task(self._commands(client), name="mqtt-commands")
            except* aiomqtt.MqttError as eg:
                self._lost(str(eg.exceptions[0]), attempt)
            except* OSError as eg:
                self._lost(str(eg.exceptions[0]), attempt)
            self.connected = False
            delay = min(self.backoff_max_s, self.backoff_min_s * 2 ** attempt)
            attempt += 1
            await asyncio.sleep(delay * self._rng.uniform(0.5, 1.5))

    def _lost(self, error: str, attempt: int) -> None:
        self.connected = False
        self.failures += 1
        self.last_error = error
        self.events.emit("mqtt_disconnected", error=error, attempt=attempt + 1,
                         connects=self.connects)

    async def _handshake(self, client: Any) -> None:
        """On every connection: commands in; on the first, delete the last flight's
        per-flight retained topics; then the newest value of every retained topic (a restarted
        broker has lost them; a queued one is not yet there) and ``online``."""
        await client.subscribe(f"{self.prefix}/cmd", qos=1)
        if not self._cleared:
            for sub in _PER_FLIGHT:
                topic = f"{self.prefix}/{sub}"
                if topic not in self._latest:
                    await client.publish(topic, b"", qos=1, retain=True, timeout=5.0)
            self._cleared = True
        # Every retained topic carries this flight's newest value before ``online`` says the
        # agent is here, so a subscriber that trusts ``online`` never reads the last flight's
        # (a queued value would otherwise go out only after ``online``); the queued older
        # values of those topics are superseded by it.
        for topic, data in list(self._latest.items()):
            if not topic.endswith("/online"):
                await client.publish(topic, data, qos=1, retain=True, timeout=5.0)
                self.published += 1
        for item in [it for it in self._queue if it[3] and it[0] in self._latest]:
            self._queue.remove(item)
        await client.publish(f"{self.prefix}/online", b"true", qos=1, retain=True, timeout=5.0)
        self.connected = True
        self.connects += 1
        self.events.emit("mqtt_connected", broker=self.broker, connects=self.connects,
                         queued=len(self._queue), dropped=self.dropped)

    async def _publisher(self, client: Any) -> None:
        while True:
            while self._queue:
                item = self._queue[0]
                topic, data, qos, retain = item
                await client.publish(topic, data, qos=qos, retain=retain, timeout=5.0)
                if self._queue and self._queue[0] is item:  # not dropped meanwhile
                    self._queue.popleft()
                self.published += 1
            self._wake.clear()
            await self._wake.wait()

    async def _commands(self, client: Any) -> None:
        async for message in client.messages:
            if message.retain:  # stored by the broker earlier: not a command given to us now
                self.events.emit("mqtt_command_ignored", topic=str(message.topic),
                                 reason="retained")
                continue
            raw = message.payload
            text = raw.decode(errors="replace") if isinstance(raw, bytes | bytearray) else str(raw)
            cmd = text.strip().strip('"').lower()
            with contextlib.suppress(ValueError, AttributeError):
                obj = json.loads(text)
                if isinstance(obj, dict):
                    cmd = str(obj.get("command", "")).lower()
            ok = True
            if cmd == "abort":
                self.control.abort.set()
            elif cmd == "pause":
                self.control.paused = True
            elif cmd == "resume":
                self.control.paused = False
            elif cmd == "continue":  # the battery is swapped: fly the next sortie
                self.control.proceed.set()
            elif cmd == "sample_done":  # [on_found] confirm = "mqtt"
                self.control.sample_done.set()
            else:
                ok = False
            self.commands.append(cmd)
            self.events.emit("mqtt_command", command=cmd, accepted=ok)
            self.publish("cmd/ack", {"command": cmd, "accepted": ok, "t_wall": time.time()},
                         qos=1, retain=False)
