"""Fixtures of the agent tests: free loopback ports, an MQTT broker, a process runner.

The broker is the real ``mosquitto`` binary on a free port when it is installed (``make
test`` installs it as root), else an in-process amqtt broker on its own event-loop thread
(``UAV_SOIL_TEST_BROKER=amqtt`` forces the fallback).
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


class Broker:
    """A broker on a free loopback port that can be stopped and started again on it."""

    def __init__(self) -> None:
        self.host = "127.0.0.1"
        self.port = free_tcp_port()
        forced = os.environ.get("UAV_SOIL_TEST_BROKER")  # "amqtt" tests the fallback
        self.kind = forced or ("mosquitto" if _mosquitto() else "amqtt")
        self._proc: subprocess.Popen[bytes] | None = None
        self._tmp = tempfile.TemporaryDirectory()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._amqtt: object = None

    @property
    def url(self) -> str:
        return f"mqtt://{self.host}:{self.port}"

    def _wait_listening(self) -> None:
        for _ in range(200):
            with contextlib.suppress(OSError), socket.create_connection(
                    (self.host, self.port), timeout=0.2):
                return
            time.sleep(0.05)
        pytest.fail(f"{self.kind} did not start listening on {self.port}")

    def start(self) -> None:
        if self.kind == "mosquitto":
            conf = Path(self._tmp.name) / "m.conf"
            conf.write_text(f"listener {self.port} 127.0.0.1\nallow_anonymous true\n"
                            "persistence false\n")
            self._proc = subprocess.Popen([str(_mosquitto()), "-c", str(conf)],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          stdin=subprocess.DEVNULL)
        else:
            self._start_amqtt()
        self._wait_listening()

    def _start_amqtt(self) -> None:
        from amqtt.broker import Broker as AmqttBroker

        loop = asyncio.new_event_loop()
        ready = threading.Event()

        def run() -> None:
            asyncio.set_event_loop(loop)
            broker = AmqttBroker({"listeners": {"default": {
                "type": "tcp", "bind": f"{self.host}:{self.port}"}}, "sys_interval": 0,
                "auth": {"allow-anonymous": True}}, loop=loop)
            self._amqtt = broker
            loop.run_until_complete(broker.start())
            ready.set()
            loop.run_forever()

        self._loop = loop
        self._thread = threading.Thread(target=run, name="amqtt-broker", daemon=True)
        self._thread.start()
        if not ready.wait(10):
            pytest.fail("amqtt broker did not start")

    def stop(self) -> None:
        if self._proc is not None:
            self._proc.send_signal(signal.SIGTERM)
            try:
                self._proc.wait(5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(5)
            self._proc = None
        if self._loop is not None and self._thread is not None:
            fut = asyncio.run_coroutine_threadsafe(self._amqtt.shutdown(), self._loop)  # type: ignore[attr-defined]
            with contextlib.suppress(Exception):
                fut.result(10)
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(10)
            self._loop = self._thread = None

    def close(self) -> None:
        self.stop()
        self._tmp.cleanup()


def _mosquitto() -> str | None:
    return shutil.which("mosquitto") or (
        "/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None)


@pytest.fixture
def mqtt_broker() -> Iterator[Broker]:
    b = Broker()
    b.start()
    try:
        yield b
    finally:
        b.close()
