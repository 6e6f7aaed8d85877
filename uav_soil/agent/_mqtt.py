"""MQTT side of the agent (aiomqtt): telemetry, state, steps, found; commands in.

Publishing never blocks flight: the flight side only appends to a bounded deque (the oldest
message is dropped when it is full, and counted); one publisher task drains it while
connected. The connection is re-established with jittered exponential backoff. Topics and
payloads: docs/mqtt.md. aiomqtt errors are translated here and never reach the flight.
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

from uav_soil.agent._events import EventLog, json_safe
from uav_soil.errors import ConfigError

if TYPE_CHECKING:
    from uav_soil.agent._agent import Control
    from uav_soil.agent._vehicle import Vehicle

__all__ = ["MqttBridge", "parse_mqtt_url"]

_RETAINED = frozenset({"state", "found", "status", "online"})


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
        self.connects = 0
        self.commands: list[str] = []
        self.connected = False
        self._task: asyncio.Task[None] | None = None
        self._tg: asyncio.TaskGroup | None = None

    # -- flight side (never blocks) ---------------------------------------------------------

    def publish(self, sub: str, payload: Any, *, qos: int = 0, retain: bool | None = None
                ) -> None:
        data = json.dumps(json_safe(payload)).encode()
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1
        self._queue.append((f"{self.prefix}/{sub}", data, qos,
                            sub in _RETAINED if retain is None else retain))
        self._wake.set()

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
        self.events.subscribe(self._on_event)
        self._tg = asyncio.TaskGroup()
        await self._tg.__aenter__()
        self._task = self._tg.create_task(self._run(), name="mqtt-connection")
        return self

    async def __aexit__(self, *exc: object) -> None:
        # Give the final state/status a moment to go out, then stop (bounded).
        end = time.monotonic() + 2.0
        while self._queue and self.connected and time.monotonic() < end:
            await asyncio.sleep(0.05)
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
                    self.connected = True
                    self.connects += 1
                    attempt = 0
                    self.events.emit("mqtt_connected", broker=f"{self.host}:{self.port}",
                                     connects=self.connects, queued=len(self._queue),
                                     dropped=self.dropped)
                    await client.subscribe(f"{self.prefix}/cmd", qos=1)
                    await client.publish(f"{self.prefix}/online", b"true", qos=1, retain=True)
                    async with asyncio.TaskGroup() as tg:
                        tg.create_task(self._publisher(client), name="mqtt-publisher")
                        tg.create_task(self._commands(client), name="mqtt-commands")
            except* aiomqtt.MqttError as eg:
                self.connected = False
                self.events.emit("mqtt_disconnected", error=str(eg.exceptions[0]),
                                 attempt=attempt + 1)
            except* OSError as eg:
                self.connected = False
                self.events.emit("mqtt_disconnected", error=str(eg.exceptions[0]),
                                 attempt=attempt + 1)
            self.connected = False
            delay = min(self.backoff_max_s, self.backoff_min_s * 2 ** attempt)
            attempt += 1
            await asyncio.sleep(delay * self._rng.uniform(0.5, 1.5))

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
            else:
                ok = False
            self.commands.append(cmd)
            self.events.emit("mqtt_command", command=cmd, accepted=ok)
            self.publish("cmd/ack", {"command": cmd, "accepted": ok, "t_wall": time.time()},
                         qos=1, retain=False)
