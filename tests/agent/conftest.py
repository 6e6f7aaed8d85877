"""Fixtures of the agent tests: free loopback ports, an MQTT broker, a process runner.

The broker is the real ``mosquitto`` binary on a free port when it is installed (``make
test`` installs it as root), else an in-process amqtt broker on its own event-loop thread.
Every wait here is bounded in time and count.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "missions"
PY = sys.executable


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fly_cmd(*args: str) -> list[str]:
    return [PY, "-m", "uav_soil.cli", "fly", *args]


def run_fly(*args: str, timeout: float = 90.0, cwd: Path | None = None
            ) -> subprocess.CompletedProcess[str]:
    return subprocess.run(fly_cmd(*args), capture_output=True, text=True, timeout=timeout,
                          cwd=cwd or REPO, stdin=subprocess.DEVNULL)


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a zombie is not running
    with contextlib.suppress(OSError):
        stat = Path(f"/proc/{pid}/stat").read_text()
        if stat.split(")")[-1].split()[0] == "Z":
            return False
    return True


@dataclass
class Broker:
    host: str
    port: int
    kind: str

    @property
    def url(self) -> str:
        return f"mqtt://{self.host}:{self.port}"


def _mosquitto() -> str | None:
    return shutil.which("mosquitto") or (
        "/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None)


@contextlib.contextmanager
def _mosquitto_broker(binary: str) -> Iterator[Broker]:
    port = free_tcp_port()
    with tempfile.TemporaryDirectory() as d:
        conf = Path(d) / "m.conf"
        conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\n"
                        "persistence false\n")
        proc = subprocess.Popen([binary, "-c", str(conf)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
        try:
            for _ in range(100):
                with contextlib.suppress(OSError), socket.create_connection(
                        ("127.0.0.1", port), timeout=0.2):
                    break
                time.sleep(0.05)
            else:
                pytest.fail("mosquitto did not start listening")
            yield Broker("127.0.0.1", port, "mosquitto")
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


@contextlib.contextmanager
def _amqtt_broker() -> Iterator[Broker]:
    from amqtt.broker import Broker as AmqttBroker

    port = free_tcp_port()
    loop = asyncio.new_event_loop()
    ready = threading.Event()
    holder: dict[str, object] = {}

    def run() -> None:
        asyncio.set_event_loop(loop)
        broker = AmqttBroker({"listeners": {"default": {"type": "tcp",
                                                          "bind": f"127.0.0.1:{port}"}},
                              "sys_interval": 0, "auth": {"allow-anonymous": True}},
                             loop=loop)
        holder["broker"] = broker
        loop.run_until_complete(broker.start())
        ready.set()
        loop.run_forever()

    t = threading.Thread(target=run, name="amqtt-broker", daemon=True)
    t.start()
    if not ready.wait(10):
        pytest.fail("amqtt broker did not start")
    try:
        yield Broker("127.0.0.1", port, "amqtt")
    finally:
        broker = holder["broker"]
        fut = asyncio.run_coroutine_threadsafe(broker.shutdown(), loop)  # type: ignore[attr-defined]
        with contextlib.suppress(Exception):
            fut.result(10)
        loop.call_soon_threadsafe(loop.stop)
        t.join(10)


@pytest.fixture
def mqtt_broker() -> Iterator[Broker]:
    binary = _mosquitto()
    cm = _mosquitto_broker(binary) if binary else _amqtt_broker()
    with cm as b:
        yield b
