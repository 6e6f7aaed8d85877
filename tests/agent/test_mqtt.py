"""MQTT against a real broker (mosquitto, else amqtt): telemetry, state changes, every step
and the retained found event arrive as JSON under uav-soil/<vehicle>/...; `abort` returns the
vehicle home; the queue is bounded and drops oldest; the retained state is this flight's
(the last flight's is cleared, `online` is false after a clean exit); broker trouble is
reported on the status line, in the end report and in summary.json."""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator
from pathlib import Path

import aiomqtt

from tests.agent.conftest import Broker, fly_cmd


async def _collect(broker: Broker, topic: str, until, timeout: float) -> list[tuple[str, dict]]:
    got: list[tuple[str, dict]] = []
    async with aiomqtt.Client(broker.host, broker.port) as c:
        await c.subscribe(topic, qos=1)
        async with asyncio.timeout(timeout):
            async for m in c.messages:
                got.append((m.topic.value, json.loads(m.payload)))
                if until(got):
                    break
    return got


@contextlib.asynccontextmanager
async def _flying(broker: Broker, out: Path, *args: str
                  ) -> AsyncIterator[asyncio.subprocess.Process]:
    """``fly --sim`` at 10x with --mqtt as a child process, killed if still running."""
    proc = await asyncio.create_subprocess_exec(
        *fly_cmd("--sim", "--speedup", "10", "--mqtt", broker.url, "--out", str(out), *args),
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
    try:
        yield proc
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()


async def _retained(broker: Broker, topic: str, window_s: float = 1.5) -> dict[str, object]:
    """The retained messages under ``topic`` (a fresh subscriber gets them at once)."""
    got: dict[str, object] = {}
    async with aiomqtt.Client(broker.host, broker.port) as c:
        await c.subscribe(topic, qos=1)
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(window_s):
                async for m in c.messages:
                    if m.retain and m.payload:
                        got[m.topic.value] = json.loads(m.payload)
    return got


def test_messages_arrive_and_found_is_retained(tmp_path: Path, mqtt_broker: Broker) -> None:
    out = tmp_path / "run"

    async def main() -> tuple[int, list[tuple[str, dict]], list[tuple[str, dict]]]:
        got: list[tuple[str, dict]] = []
        async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
            await c.subscribe("uav-soil/uav1/#", qos=1)
            async with _flying(mqtt_broker, out, "--seed", "6") as proc:
                async with asyncio.timeout(90):
                    async for m in c.messages:
                        if not m.payload:  # the last flight's retained topic deleted
                            continue
                        got.append((m.topic.value, json.loads(m.payload)))
                        if (m.topic.value == "uav-soil/uav1/status"
                                and got[-1][1].get("event") == "end"):
                            break
                code = await asyncio.wait_for(proc.wait(), 30)
        # a late subscriber still gets the retained found event
        late = await _collect(mqtt_broker, "uav-soil/uav1/found",
                              lambda g: g[-1][0] == "uav-soil/uav1/found", 10)
        return code, got, late

    code, got, late = asyncio.run(main())
    assert code == 0
    topics = [t for t, _ in got]
    for sub in ("telemetry", "state", "step", "found", "status"):
        assert f"uav-soil/uav1/{sub}" in topics, sub
    tel = next(p for t, p in got if t.endswith("/telemetry"))
    assert {"north_m", "east_m", "height_m", "mode", "armed", "state"} <= set(tel)
    states = [p["state"] for t, p in got if t.endswith("/state")]
    assert "commanding" in states and "ending" in states
    steps = [p for t, p in got if t.endswith("/step")]
    summary = json.loads((out / "summary.json").read_text())
    assert len(steps) == summary["steps"]  # every search step was published
    assert steps[-1]["found"] is True
    found = [p for t, p in late if t == "uav-soil/uav1/found"]
    assert found and found[0]["found"] is True and found[0]["event"] == "step"


def test_abort_returns_to_launch(tmp_path: Path, mqtt_broker: Broker) -> None:
    out = tmp_path / "run"

    async def main() -> tuple[int, list[str]]:
        acks: list[str] = []
        async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
            await c.subscribe("uav-soil/uav1/step", qos=1)
            await c.subscribe("uav-soil/uav1/cmd/ack", qos=1)
            async with _flying(mqtt_broker, out, "--seed", "3") as proc:
                async with asyncio.timeout(60):
                    async for m in c.messages:
                        if m.topic.value.endswith("/step"):
                            if json.loads(m.payload)["step"] >= 2 and not acks:
                                await c.publish("uav-soil/uav1/cmd", b"abort", qos=1)
                                acks.append("sent")
                        elif m.topic.value.endswith("/cmd/ack"):
                            acks.append(json.loads(m.payload)["command"])
                            break
                code = await asyncio.wait_for(proc.wait(), 30)
        return code, acks

    code, acks = asyncio.run(main())
    assert acks == ["sent", "abort"]
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "aborted"
    ev = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    assert [e["mode"] for e in ev if e["event"] == "mode_set"][-1] == "rtl"


def test_publish_queue_is_bounded_drop_oldest() -> None:
    from uav_soil.agent._mqtt import MqttBridge
    from uav_soil.flight._flight import Control
    from uav_soil.records._events import EventLog

    async def main() -> MqttBridge:
        b = MqttBridge("mqtt://127.0.0.1:1", "uav1", EventLog(None), vehicle=None,  # type: ignore[arg-type]
                       control=Control(), queue_size=10)
        for i in range(25):
            b.publish("event", {"i": i})
        return b

    b = asyncio.run(main())
    assert b.dropped == 15
    assert [json.loads(d)["i"] for _, d, _, _ in b._queue] == list(range(15, 25))


def test_retained_topics_are_current_before_online_is_announced() -> None:
    """Seen in CI: a subscriber that read the retained topics on ``online = true`` still got
    the last flight's ``status``, because this flight's queued one went out after ``online``."""
    from uav_soil.agent._mqtt import MqttBridge
    from uav_soil.flight._flight import Control
    from uav_soil.records._events import EventLog

    class Recorder:  # the part of aiomqtt.Client the handshake uses, in order
        def __init__(self) -> None:
            self.sent: list[tuple[str, bytes, bool]] = []

        async def subscribe(self, topic: str, qos: int = 0) -> None:
            pass

        async def publish(self, topic: str, payload: bytes, qos: int = 0, retain: bool = False,
                          timeout: float | None = None) -> None:
            self.sent.append((topic, payload, retain))

    async def main() -> tuple[list[tuple[str, bytes, bool]], MqttBridge]:
        b = MqttBridge("mqtt://127.0.0.1:1", "uav1", EventLog(None), vehicle=None,  # type: ignore[arg-type]
                       control=Control())
        b.publish("status", {"status": "running"}, qos=1)  # queued before the broker is up
        b.publish("event", {"event": "start"})
        rec = Recorder()
        await b._handshake(rec)
        return rec.sent, b

    sent, b = asyncio.run(main())
    topics = [t for t, _, _ in sent]
    online = topics.index("uav-soil/uav1/online")
    assert "uav-soil/uav1/status" in topics[:online]  # this flight's status, then online
    assert json.loads(sent[topics.index("uav-soil/uav1/status")][1]) == {"status": "running"}
    # the stale per-flight topics are deleted first, and the queued status is not sent twice
    assert {("uav-soil/uav1/state", b""), ("uav-soil/uav1/found", b"")} <= {
        (t, d) for t, d, _ in sent[:online]}
    assert [t for t, *_ in b._queue] == ["uav-soil/uav1/event"]


def test_unreachable_broker_never_blocks_the_flight(tmp_path: Path) -> None:
    from tests.agent.conftest import free_tcp_port, run_fly

    out = tmp_path / "run"
    port = free_tcp_port()
    r = run_fly("--sim", "--seed", "5", "--speedup", "25", "--mqtt",
                f"mqtt://127.0.0.1:{port}", "--out", str(out), "--live")
    assert r.returncode == 0, r.stderr
    ev = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    assert any(e["event"] == "mqtt_disconnected" for e in ev)  # it kept trying, in the back
    # ... and says so: in summary.json, the end report and the live status line
    mq = json.loads((out / "summary.json").read_text())["mqtt"]
    assert mq["broker"] == f"127.0.0.1:{port}" and mq["ever_connected"] is False
    assert mq["failures"] >= 1 and mq["last_error"] and mq["published"] == 0
    assert mq["unsent"] + mq["dropped"] > 0
    assert f"mqtt         127.0.0.1:{port}: NEVER connected" in r.stdout
    assert "mqtt DOWN (never connected)" in r.stderr


def test_retained_state_is_this_flights_and_offline_after_clean_exit(
        tmp_path: Path, mqtt_broker: Broker) -> None:
    """The last flight left found/status/state retained and online true; a new flight must
    not show them, and its clean exit must leave online false."""
    out = tmp_path / "run"
    stale = {"stale": True, "found": True, "status": "found", "state": "closed"}

    async def main() -> tuple[int, dict[str, object], dict[str, object]]:
        async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
            for sub in ("found", "status", "state"):
                await c.publish(f"uav-soil/uav1/{sub}", json.dumps(stale), qos=1, retain=True)
            await c.publish("uav-soil/uav1/online", b"true", qos=1, retain=True)
        assert len(await _retained(mqtt_broker, "uav-soil/uav1/#")) == 4  # the stale flight
        during: dict[str, object] = {}
        async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
            await c.subscribe("uav-soil/uav1/online", qos=1)
            await c.subscribe("uav-soil/uav1/step", qos=1)
            async with _flying(mqtt_broker, out, "--seed", "3") as proc:
                async with asyncio.timeout(60):
                    async for m in c.messages:
                        if m.topic.value.endswith("/online") and not m.retain:
                            # the agent is connected: what would a new subscriber believe?
                            during = await _retained(mqtt_broker, "uav-soil/uav1/#")
                        elif m.topic.value.endswith("/step") and during:
                            await c.publish("uav-soil/uav1/cmd", b"abort", qos=1)
                            break
                code = await asyncio.wait_for(proc.wait(), 30)
        after = await _retained(mqtt_broker, "uav-soil/uav1/#")
        return code, during, after

    code, during, after = asyncio.run(main())
    assert code == 1
    assert not any(isinstance(p, dict) and p.get("stale") for p in during.values()), during
    assert "uav-soil/uav1/found" not in during  # deleted, this flight found nothing yet
    assert during["uav-soil/uav1/online"] is True
    status = during["uav-soil/uav1/status"]
    assert isinstance(status, dict) and status["status"] in ("running", "aborted")
    assert after["uav-soil/uav1/online"] is False  # a clean exit, like the will on a crash
    end = after["uav-soil/uav1/status"]
    assert isinstance(end, dict) and end["event"] == "end" and end["status"] == "aborted"
    assert "uav-soil/uav1/found" not in after
    assert not any(isinstance(p, dict) and p.get("stale") for p in after.values()), after
    mq = json.loads((out / "summary.json").read_text())["mqtt"]
    assert mq["ever_connected"] is True and mq["connects"] >= 1
    assert mq["unsent"] == 0 and mq["dropped"] == 0 and mq["published"] > 0


def test_pause_holds_between_steps_and_resume_continues(tmp_path: Path,
                                                        mqtt_broker: Broker) -> None:
    out = tmp_path / "run"

    async def main() -> tuple[int, list[int], list[int]]:
        during: list[int] = []
        after: list[int] = []
        async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
            await c.subscribe("uav-soil/uav1/step", qos=1)
            await c.subscribe("uav-soil/uav1/event", qos=0)
            await c.subscribe("uav-soil/uav1/telemetry", qos=0)  # a 4 Hz clock tick
            phase = "before"
            paused_at = 0.0
            async with _flying(mqtt_broker, out, "--seed", "3") as proc:
                async with asyncio.timeout(60):
                    async for m in c.messages:
                        p = json.loads(m.payload)
                        now = asyncio.get_running_loop().time()
                        if m.topic.value.endswith("/step"):
                            if phase == "before" and p["step"] >= 2:
                                await c.publish("uav-soil/uav1/cmd", b"pause", qos=1)
                                phase = "pausing"
                            elif phase == "paused":
                                during.append(p["step"])
                            elif phase == "resumed":
                                after.append(p["step"])
                                if len(after) >= 3:
                                    await c.publish("uav-soil/uav1/cmd", b"abort", qos=1)
                                    break
                        elif p.get("event") == "paused" and phase == "pausing":
                            phase, paused_at = "paused", now
                        if phase == "paused" and now - paused_at > 1.5:
                            await c.publish("uav-soil/uav1/cmd", b"resume", qos=1)
                            phase = "resumed"
                code = await asyncio.wait_for(proc.wait(), 30)
        return code, during, after

    code, during, after = asyncio.run(main())
    assert during == []  # no search step while paused
    assert len(after) >= 3 and after == sorted(after)
    assert code == 1
    kinds = [json.loads(ln)["event"] for ln in (out / "events.jsonl").read_text().splitlines()]
    assert "paused" in kinds and "resumed" in kinds


def test_broker_restart_mid_flight_reconnects(tmp_path: Path, mqtt_broker: Broker) -> None:
    out = tmp_path / "run"

    async def steps_after(min_step: int, timeout: float) -> int:
        for _ in range(50):  # the broker may take a moment to accept clients again
            try:
                async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
                    await c.subscribe("uav-soil/uav1/step", qos=1)
                    async with asyncio.timeout(timeout):
                        async for m in c.messages:
                            step = int(json.loads(m.payload)["step"])
                            if step >= min_step:
                                return step
            except aiomqtt.MqttError:
                await asyncio.sleep(0.1)
        raise AssertionError("no step message")

    async def main() -> int:
        async with _flying(mqtt_broker, out, "--seed", "3") as proc:
            first = await steps_after(2, 30)
            await asyncio.to_thread(mqtt_broker.stop)
            await asyncio.sleep(1.0)  # the flight goes on without a broker
            await asyncio.to_thread(mqtt_broker.start)
            later = await steps_after(first + 3, 30)
            assert later > first
            # the restarted broker lost the retained state; the agent has published it again
            kept = await _retained(mqtt_broker, "uav-soil/uav1/#")
            assert kept["uav-soil/uav1/online"] is True, kept
            assert kept["uav-soil/uav1/state"]["state"] == "commanding", kept  # type: ignore[index]
            assert kept["uav-soil/uav1/status"]["status"] == "running", kept  # type: ignore[index]
            async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
                await c.publish("uav-soil/uav1/cmd", b"abort", qos=1)
            return await asyncio.wait_for(proc.wait(), 30)

    code = asyncio.run(main())
    assert code == 1
    ev = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    kinds = [e["event"] for e in ev]
    assert "mqtt_disconnected" in kinds
    connects = [e for e in ev if e["event"] == "mqtt_connected"]
    assert len(connects) >= 2
    assert json.loads((out / "summary.json").read_text())["status"] == "aborted"


def test_a_retained_command_is_not_obeyed(tmp_path: Path, mqtt_broker: Broker) -> None:
    """Someone once published `abort` retained: every later flight would abort at take-off."""
    from tests.agent.conftest import MISSIONS

    mission = tmp_path / "three-steps.toml"
    mission.write_text((MISSIONS / "paper-high-visibility.toml").read_text().replace(
        "max_steps = 300", "max_steps = 3"))
    out = tmp_path / "run"

    async def main() -> int:
        async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
            await c.publish("uav-soil/uav1/cmd", b"abort", qos=1, retain=True)
        async with _flying(mqtt_broker, out, "--seed", "3", "--mission", str(mission)) as proc:
            return await asyncio.wait_for(proc.wait(), 90)

    code = asyncio.run(main())
    summary = json.loads((out / "summary.json").read_text())
    assert (code, summary["status"]) == (1, "not_found")  # flown to the end, not aborted
    ev = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    assert any(e["event"] == "mqtt_command_ignored" for e in ev)
    assert not any(e["event"] == "abort_requested" for e in ev)
