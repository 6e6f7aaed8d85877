"""Real PX4 in the loop (opt in): PX4 SIH, the follower camera and the agent, on loopback.

``PX4_SIH_BUILD`` names a ``px4_sitl_default`` build folder (the one holding ``bin/px4`` and
``etc``; how to build it: docs/flying.md, "Real PX4 SITL"). Unset, every test here is skipped
with that reason, so a plain ``pytest`` stays clean; ``make sitl-test`` runs them.

PX4's ports are fixed (it sends to 14540 and 14550, listens on 18570/14580), so these tests
need them free and run one PX4 at a time. PX4 runs in real time: a flight takes minutes.
Everything started here is stopped by its own PID (PX4 by its own process group, which it
leads), every wait is bounded.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
MISSION = REPO / "missions" / "paper-high-visibility.toml"
AGENT_PORT, FOLLOW_PORT = 14540, 14550  # where PX4 SITL sends (onboard, GCS links)
BOOT_TIMEOUT_S = 90.0


def px4_build() -> Path | None:
    raw = os.environ.get("PX4_SIH_BUILD", "").strip()
    return Path(raw).expanduser() if raw else None


def _skip_reason() -> str | None:
    build = px4_build()
    if build is None:
        return ("PX4_SIH_BUILD is not set: point it at a px4_sitl_default build folder "
                "(docs/flying.md, 'Real PX4 SITL') and run make sitl-test")
    if not (build / "bin" / "px4").is_file() or not (build / "etc").is_dir():
        return f"PX4_SIH_BUILD={build} holds no bin/px4 and etc/: not a px4_sitl_default build"
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    reason = _skip_reason()
    for item in items:
        if "tests/sitl" in str(item.fspath).replace(os.sep, "/"):
            item.add_marker(pytest.mark.sitl)
            if reason:
                item.add_marker(pytest.mark.skip(reason=reason))


def _stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGINT, *, group: bool = False,
          timeout_s: float = 20.0) -> int | None:
    """Stop a process we started: ``sig``, then SIGTERM, then SIGKILL, each bounded."""
    for s in (sig, signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is not None:
            break
        with contextlib.suppress(ProcessLookupError):
            if group:
                os.killpg(proc.pid, s)  # PX4 leads its own group (start_new_session)
            else:
                proc.send_signal(s)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            continue
    return proc.returncode


@dataclass
class Px4:
    """A running PX4 SIH."""

    proc: subprocess.Popen[bytes]
    build: Path
    workdir: Path
    log: Path

    def console(self, *args: str, timeout_s: float = 15.0) -> subprocess.CompletedProcess[str]:
        """A PX4 console command through its client binary, e.g. ``commander mode
        auto:loiter`` (what a pilot types in the pxh shell)."""
        tool = self.build / "bin" / f"px4-{args[0]}"
        return subprocess.run([str(tool), *args[1:]], capture_output=True, text=True,
                              timeout=timeout_s, cwd=self.workdir, stdin=subprocess.DEVNULL)


@pytest.fixture
def px4(tmp_path: Path) -> Iterator[Px4]:
    build = px4_build()
    assert build is not None
    work = tmp_path / "px4"
    work.mkdir()
    log = tmp_path / "px4.log"
    env = dict(os.environ, PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim")
    with log.open("wb") as fh:
        proc = subprocess.Popen([str(build / "bin" / "px4"), "-d", str(build / "etc"), "-w",
                                 str(work)], cwd=work, env=env, stdout=fh,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
    try:
        end = time.monotonic() + BOOT_TIMEOUT_S
        while time.monotonic() < end:
            if proc.poll() is not None:
                pytest.fail(f"PX4 exited with {proc.returncode}: {log.read_text()[-2000:]}")
            if b"Ready for takeoff" in log.read_bytes():
                break
            time.sleep(0.5)
        else:
            pytest.fail(f"PX4 SIH not ready within {BOOT_TIMEOUT_S:.0f} s: "
                        f"{log.read_text()[-2000:]}")
        yield Px4(proc=proc, build=build, workdir=work, log=log)
    finally:
        _stop(proc, signal.SIGINT, group=True)


def world_flags(seed: int) -> list[str]:
    """The follower's world for the mission (home comes from PX4's HOME_POSITION)."""
    from uav_soil.agent._mission import load_mission
    m = load_mission(MISSION)
    s = m.sim
    flags = ["--seed", str(seed), "--resolution", repr(s.resolution_m_px), "--map-size",
             str(s.size_px), "--visibility", repr(s.theta), "--hfov", repr(m.camera.hfov_deg)]
    if s.abundance > 0:
        flags += ["--abundance", repr(s.abundance)]
    return flags


@contextlib.contextmanager
def follower(seed: int, log_dir: Path, *extra: str) -> Iterator[dict[str, object]]:
    """``sim-vehicle camera --follow udpin:127.0.0.1:14550 --out udp:127.0.0.1:14540``."""
    err = (log_dir / "follower.stderr").open("wb")
    proc = subprocess.Popen([PY, "-m", "sim_vehicle", "camera", "--follow",
                             f"udpin:127.0.0.1:{FOLLOW_PORT}", "--out",
                             f"udp:127.0.0.1:{AGENT_PORT}", *world_flags(seed), *extra],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=err,
                            stdin=subprocess.DEVNULL)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        ready = json.loads(line or b"{}")
        assert ready.get("event") == "ready", (log_dir / "follower.stderr").read_text()
        yield ready
    finally:
        _stop(proc, signal.SIGINT)
        err.close()


def agent(out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([PY, "-m", "uav_soil.cli", "fly", "--connect",
                             f"udpin://127.0.0.1:{AGENT_PORT}", "--allow-arm", "--mission",
                             str(MISSION), "--out", str(out), "--no-live", *extra],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True)


def events(out: Path) -> list[dict[str, object]]:
    path = out / "events.jsonl"
    if not path.exists():
        return []
    rows = []
    for ln in path.read_text().splitlines():
        with contextlib.suppress(ValueError):
            rows.append(json.loads(ln))
    return rows


def wait_for_event(proc: subprocess.Popen[str], out: Path, kind: str, timeout_s: float
                   ) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        if any(e.get("event") == kind for e in events(out)):
            return True
        time.sleep(0.5)
    return any(e.get("event") == kind for e in events(out))


def finish(proc: subprocess.Popen[str], timeout_s: float) -> tuple[int, str, str]:
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        _stop(proc, signal.SIGINT, timeout_s=30.0)
        stdout, stderr = proc.communicate(timeout=10)
        pytest.fail(f"the agent did not finish within {timeout_s:.0f} s: {stderr[-2000:]}")
    return int(proc.returncode), stdout, stderr
