"""Helpers for the sim_vehicle tests: loopback only, free ports, bounded waits."""

from __future__ import annotations

import contextlib
import json
import os
import queue
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil is imported anywhere

from sim_vehicle.config import LinkConfig, SimConfig, VehicleConfig
from sim_vehicle.shell import SimThread
from sim_vehicle.world import WorldConfig

REPO = Path(__file__).resolve().parents[2]
PYTHON = sys.executable


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def small_world(**kw: Any) -> WorldConfig:
    """A 200 px map (20 m field) keeps world generation cheap in tests."""
    base: dict[str, Any] = {"seed": 1, "abundance": 0.2, "map_size_px": 400}
    base.update(kw)
    return WorldConfig(**base)


def sim_config(*, out_port: int | None = None, speedup: float = 20.0, count: int = 1,
               autopilot: str = "px4", world: WorldConfig | None = None,
               params: tuple[tuple[str, float], ...] = (), signing_key: bytes | None = None,
               ekf_ready_s: float | None = None, loss: float = 0.0,
               latency_ms: float = 0.0) -> SimConfig:
    outs = (("127.0.0.1", out_port),) if out_port else ()
    return SimConfig(world=world or small_world(),
                     vehicle=VehicleConfig(autopilot=autopilot, params=params,  # type: ignore[arg-type]
                                           ekf_ready_s=ekf_ready_s),
                     link=LinkConfig(bind=("127.0.0.1", 0), outs=outs, signing_key=signing_key,
                                     loss=loss, latency_ms=latency_ms),
                     count=count, speedup=speedup)


@contextlib.contextmanager
def sim_thread(**kw: Any) -> Iterator[SimThread]:
    st = SimThread(sim_config(**kw))
    with st:
        yield st


class SimProcess:
    """``python -m sim_vehicle ...`` as a child process; reads the ready line."""

    def __init__(self, args: list[str], *, timeout_s: float = 30.0) -> None:
        self.proc = subprocess.Popen([PYTHON, "-m", "sim_vehicle", *args], cwd=REPO,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self._lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()
        try:
            line = self._lines.get(timeout=timeout_s)
        except queue.Empty:
            self.stop()
            raise RuntimeError("simulator printed no ready line") from None
        self.ready: dict[str, Any] = json.loads(line)

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.put(line)

    def next_line(self, timeout_s: float = 10.0) -> str | None:
        try:
            return self._lines.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def stop(self, sig: int = 15) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        return int(self.proc.returncode)

    def stderr(self) -> str:
        assert self.proc.stderr is not None
        try:
            return self.proc.stderr.read() or ""
        except ValueError:
            return ""


@contextlib.contextmanager
def sim_process(args: list[str]) -> Iterator[SimProcess]:
    sp = SimProcess(args)
    try:
        yield sp
    finally:
        sp.stop()


def wait_until(pred: Callable[[], bool], timeout_s: float, step_s: float = 0.02) -> bool:
    """Poll ``pred`` until true or the time runs out (bounded)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step_s)
    return bool(pred())


class Gcs:
    """A pymavlink ground station on a udpin port the simulator sends to."""

    def __init__(self, port: int, *, sysid: int = 255) -> None:
        from pymavlink import mavutil
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect("ardupilotmega")  # MAVLink 2 even if mavutil was imported earlier
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                               source_component=190)
        self.mav = self.conn.mav

    def recv(self, types: str | list[str], timeout_s: float = 5.0,
             cond: Callable[[Any], bool] | None = None, src_comp: int | None = None) -> Any:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.conn.recv_match(type=types, blocking=True, timeout=0.1)
            if m is None:
                continue
            if src_comp is not None and m.get_srcComponent() != src_comp:
                continue
            if cond is None or cond(m):
                return m
        return None

    def drain(self, limit: int = 10_000) -> None:
        """Discard what is queued (a real station reads continuously; tests read in bursts)."""
        for _ in range(limit):
            if self.conn.recv_match(blocking=False) is None:
                return

    def command(self, cmd: int, *params: float, comp: int = 1, sysid: int = 1,
                timeout_s: float = 5.0) -> Any:
        self.drain()
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(sysid, comp, cmd, 0, *p)
        return self.recv("COMMAND_ACK", timeout_s, cond=lambda m: m.command == cmd,
                         src_comp=comp)

    def close(self) -> None:
        self.conn.close()
