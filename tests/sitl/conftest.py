"""Real autopilots in the loop (opt in): PX4 SIH or ArduCopter SITL, the follower camera and
the agent, on loopback.

``PX4_SIH_BUILD`` names a ``px4_sitl_default`` build folder (the one holding ``bin/px4`` and
``etc``; how to build it: docs/flying.md, "Real PX4 SITL"). ``ARDUCOPTER_SITL`` names a built
``arducopter`` SITL binary (``build/sitl/bin/arducopter`` in an ArduPilot tree; its defaults
are that tree's ``Tools/autotest/default_params/copter.parm``, or ``ARDUCOPTER_DEFAULTS``;
docs/flying.md, "ArduPilot SITL"). A test that needs one that is unset is skipped with the
reason, so a plain ``pytest`` stays clean; ``make sitl-test`` runs them.

Both autopilots send to the fixed ports 14540 (the agent) and 14550 (the follower), so these
tests need them free and run one autopilot at a time. Both run in real time: a flight takes
minutes. Everything started here is stopped by its own PID (each autopilot by its own process
group, which it leads), every wait is bounded.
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


def _px4_skip_reason() -> str | None:
    build = px4_build()
    if build is None:
        return ("PX4_SIH_BUILD is not set: point it at a px4_sitl_default build folder "
                "(docs/flying.md, 'Real PX4 SITL') and run make sitl-test")
    if not (build / "bin" / "px4").is_file() or not (build / "etc").is_dir():
        return f"PX4_SIH_BUILD={build} holds no bin/px4 and etc/: not a px4_sitl_default build"
    return None


def arducopter_sitl() -> tuple[Path, Path] | None:
    """The arducopter SITL binary and its defaults file, from the environment."""
    raw = os.environ.get("ARDUCOPTER_SITL", "").strip()
    if not raw:
        return None
    binary = Path(raw).expanduser().absolute()
    defaults = os.environ.get("ARDUCOPTER_DEFAULTS", "").strip()
    if defaults:
        return binary, Path(defaults).expanduser().absolute()
    tree = binary.parents[3] if len(binary.parents) > 3 else binary.parent
    # build/sitl/bin/arducopter -> the tree's Tools/autotest/default_params/copter.parm
    return binary, tree / "Tools" / "autotest" / "default_params" / "copter.parm"


def _arducopter_skip_reason() -> str | None:
    found = arducopter_sitl()
    if found is None:
        return ("ARDUCOPTER_SITL is not set: point it at a built build/sitl/bin/arducopter "
                "(docs/flying.md, 'ArduPilot SITL') and run make sitl-test")
    binary, parm = found
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        return f"ARDUCOPTER_SITL={binary} is not an executable file"
    if not parm.is_file():
        return (f"no ArduCopter defaults at {parm}: set ARDUCOPTER_DEFAULTS to "
                "Tools/autotest/default_params/copter.parm")
    return None


_NEEDS = {"px4": _px4_skip_reason, "arducopter": _arducopter_skip_reason}
"""Each autopilot fixture and why a test using it is skipped (None: it can run)."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    reasons = {name: why() for name, why in _NEEDS.items()}
    for item in items:
        if "tests/sitl" not in str(item.fspath).replace(os.sep, "/"):
            continue
        item.add_marker(pytest.mark.sitl)
        names = getattr(item, "fixturenames", ())
        used = [n for n in _NEEDS if n in names] or list(_NEEDS)  # no fixture: needs both
        why = [reasons[n] for n in used if reasons[n]]
        if why:
            item.add_marker(pytest.mark.skip(reason="; ".join(why)))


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


SITL_HOME = (47.397742, 8.545594, 488.0)
"""Where ArduCopter SITL is started: PX4 SIH's home, so one field serves both."""


@dataclass
class ArduCopter:
    """A running ArduCopter SITL."""

    proc: subprocess.Popen[bytes]
    workdir: Path
    log: Path


@pytest.fixture
def arducopter(tmp_path: Path) -> Iterator[ArduCopter]:
    """``arducopter --model + --defaults copter.parm -w --serial0 udpclient:127.0.0.1:14540
    --serial1 udpclient:127.0.0.1:14550`` (docs/flying.md), home at :data:`SITL_HOME`; ready
    once its heartbeat reaches 14550 (listened to here, then let go for the follower)."""
    from pymavlink import mavutil

    found = arducopter_sitl()
    assert found is not None
    binary, parm = found
    work = tmp_path / "arducopter"
    work.mkdir()
    log = tmp_path / "arducopter.log"
    lat, lon, alt = SITL_HOME
    listen = mavutil.mavlink_connection(f"udpin:127.0.0.1:{FOLLOW_PORT}")
    with log.open("wb") as fh:
        proc = subprocess.Popen([str(binary), "--model", "+", "--speedup", "1", "-w",
                                 "--home", f"{lat},{lon},{alt},0", "--defaults", str(parm),
                                 "--serial0", f"udpclient:127.0.0.1:{AGENT_PORT}",
                                 "--serial1", f"udpclient:127.0.0.1:{FOLLOW_PORT}"],
                                cwd=work, stdout=fh, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        end = time.monotonic() + BOOT_TIMEOUT_S
        hb = None
        while hb is None and time.monotonic() < end:
            if proc.poll() is not None:
                pytest.fail(f"arducopter exited with {proc.returncode}: "
                            f"{log.read_text(errors='replace')[-2000:]}")
            hb = listen.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        listen.close()
        if hb is None:
            pytest.fail(f"ArduCopter SITL sent no heartbeat within {BOOT_TIMEOUT_S:.0f} s: "
                        f"{log.read_text(errors='replace')[-2000:]}")
        yield ArduCopter(proc=proc, workdir=work, log=log)
    finally:
        listen.close()
        _stop(proc, signal.SIGINT, group=True)


def sampling_field(tmp: Path, *, speedup: float = 1.0) -> tuple[Path, list[str]]:
    """A two-cell grid sampling job at :data:`SITL_HOME`: a 80 m x 40 m field cut in two
    40 m cells, each with a soil disc of 8 m radius on a map written here; returns the mission
    and the follower's world flags (the same map)."""
    import cv2
    import numpy as np

    from uav_soil.frames import GeoPoint, LocalFrame

    res_m, size_px = 0.25, 481  # +-60 m around home
    frame = LocalFrame(GeoPoint(*SITL_HOME))
    ring = [frame.to_geodetic(n, e) for n, e in ((-20.0, -40.0), (-20.0, 40.0),
                                                 (20.0, 40.0), (20.0, -40.0))]
    coords = [[g.lon_deg, g.lat_deg] for g in ring]
    (tmp / "field.geojson").write_text(json.dumps({
        "type": "Feature", "properties": {"name": "two cells"},
        "geometry": {"type": "Polygon", "coordinates": [[*coords, coords[0]]]}}))
    mask = np.zeros((size_px, size_px), np.uint8)
    c = size_px // 2
    for e in (-20.0, 20.0):
        cv2.circle(mask, (c + round(e / res_m), c), round(8.0 / res_m), 255, -1)
    cv2.imwrite(str(tmp / "soil.png"), mask)
    text = (REPO / "uav_soil/missions/grid-sampling.toml").read_text()
    for old, new in (('boundary = "fields/demo-farm.geojson"', 'boundary = "field.geojson"'),
                     ("cell_m = 100.0", "cell_m = 40.0"),
                     ("size_px = 800", f'size_px = {size_px}\nmap = "soil.png"'),
                     ("speedup = 40.0", f"speedup = {speedup}")):
        assert old in text, old
        text = text.replace(old, new)
    # real autopilots boot slowly (ArduCopter's EKF): wait for them
    text += "\n[safety]\nconnect_timeout_s = 180.0\n"
    path = tmp / "two-cells.toml"
    path.write_text(text)
    from uav_soil.mission._mission import load_mission
    m = load_mission(path)
    flags = ["--map", str(tmp / "soil.png"), "--resolution", repr(res_m), "--hfov",
             repr(m.camera.hfov_deg), "--visibility", repr(m.sim.theta)]
    return path, flags


def world_flags(seed: int) -> list[str]:
    """The follower's world for the mission (home comes from PX4's HOME_POSITION)."""
    from uav_soil.mission._mission import load_mission
    m = load_mission(MISSION)
    s = m.sim
    flags = ["--seed", str(seed), "--resolution", repr(s.resolution_m_px), "--map-size",
             str(s.size_px), "--visibility", repr(s.theta), "--hfov", repr(m.camera.hfov_deg)]
    if s.abundance > 0:
        flags += ["--abundance", repr(s.abundance)]
    return flags


@contextlib.contextmanager
def follower(seed: int, log_dir: Path, *extra: str, world: list[str] | None = None
             ) -> Iterator[dict[str, object]]:
    """``sim-vehicle camera --follow udpin:127.0.0.1:14550 --out udp:127.0.0.1:14540`` with
    the paper mission's world of ``seed``, or the ``world`` flags given."""
    err = (log_dir / "follower.stderr").open("wb")
    flags = world_flags(seed) if world is None else ["--seed", str(seed), *world]
    proc = subprocess.Popen([PY, "-m", "sim_vehicle", "camera", "--follow",
                             f"udpin:127.0.0.1:{FOLLOW_PORT}", "--out",
                             f"udp:127.0.0.1:{AGENT_PORT}", *flags, *extra],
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


def agent(out: Path, *extra: str, mission: Path = MISSION) -> subprocess.Popen[str]:
    return subprocess.Popen([PY, "-m", "uav_soil.cli", "fly", "--connect",
                             f"udpin://127.0.0.1:{AGENT_PORT}", "--allow-arm", "--mission",
                             str(mission), "--out", str(out), "--no-live", *extra],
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
