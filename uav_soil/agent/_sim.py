"""``fly --sim``: sim-vehicle as a child process with a world that matches the mission.

The agent opens its own UDP socket first (port 0 → a free port) and starts the simulator with
``--out udp:127.0.0.1:<that port> --bind 127.0.0.1:0``, so no port is guessed. The child gets
``PR_SET_PDEATHSIG`` (Linux) so it dies with the agent even on SIGKILL, and its own session, so
a Ctrl-C in the terminal (SIGINT to the whole foreground process group) reaches only the agent:
the simulator keeps flying while the agent holds and returns, and is stopped only after the end
actions, with SIGINT (it prints its final status), then SIGTERM, then SIGKILL — only that PID.
Before it starts, the mission area must lie inside the simulated world (a ConfigError, exit 2,
otherwise): outside it the simulator's fence refuses the setpoints and its failsafe takes over.
The world is centred on the field's reference point (``[area] home``) and the simulated
vehicle boots at ``[sim] home`` (default: ``[area] home``) or ``--sim-takeoff``, which must obey
the take-off rule (in the field or within ``[area] takeoff_distance_m`` of it).
The world is recomputed here from the same seed and flags with :mod:`uav_soil.world`, to judge
whether the found point lies in soil.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import json
import signal
import sys
from pathlib import Path
from typing import Any

from uav_soil.errors import ConfigError, VehicleError
from uav_soil.field.where import offset_from_field
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.mission._mission import Mission
from uav_soil.mission._sim_world import SimWorld, sim_map_size_px, sim_world

__all__ = ["SimProcess"]

_EFFECT_FLAGS = {"gps_noise_m": "--gps-noise", "gps_bias_walk_m_s": "--gps-bias-walk",
                 "wind_m_s": "--wind", "wind_from_deg": "--wind-from", "gust_m_s": "--gust",
                 "capture_latency_ms": "--capture-latency-ms"}
"""sim-vehicle's flag of each ``[sim]`` field-effect key."""


def _pdeathsig() -> None:  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class SimProcess:
    """sim-vehicle as a child process; an async context manager."""

    def __init__(self, mission: Mission, *, out_port: int, seed: int, speedup: float,
                 autopilot: str = "px4", loss: float = 0.0, log_dir: Path | None = None,
                 extra_args: tuple[str, ...] = (), ready_timeout_s: float = 30.0,
                 gcs: tuple[str, ...] = (), takeoff: tuple[float, float] | None = None,
                 lockstep: bool = True) -> None:
        self.mission = mission
        self.takeoff_override = takeoff
        """``--sim-takeoff``: rehearse a take-off at this lat/lon instead of ``[sim] home``."""
        self.out_port = out_port
        self.seed = seed
        self.speedup = speedup
        self.autopilot = autopilot
        self.loss = loss
        self.log_dir = log_dir
        self.extra_args = extra_args
        self.gcs = gcs  # ground stations the simulator also talks to (sim-vehicle --gcs)
        self.ready_timeout_s = ready_timeout_s
        self.lockstep = lockstep
        """``sim-vehicle --lockstep``: the agent paces vehicle time (the same vehicle time at
        any speed-up: the agent's own time is not the vehicle's)."""
        self.proc: asyncio.subprocess.Process | None = None
        self.ready: dict[str, Any] = {}
        self.final: dict[str, Any] | None = None
        self._stderr: Any = None
        self._world: SimWorld | None = None

    @property
    def world_center(self) -> GeoPoint:
        """The simulated map's centre: the field's reference point (``[area] home``), so the
        world lies where the field does whatever the take-off point; without one (a box
        mission) the simulated vehicle's home."""
        m, s = self.mission, self.mission.sim
        return m.home if m.home is not None else GeoPoint(s.home_lat_deg, s.home_lon_deg,
                                                          s.home_alt_m)

    @property
    def takeoff(self) -> GeoPoint:
        """Where the simulated vehicle boots, at the world's (flat) ground altitude."""
        s, c = self.mission.sim, self.world_center
        lat, lon = self.takeoff_override or (s.home_lat_deg, s.home_lon_deg)
        return GeoPoint(lat, lon, c.alt_m)

    def check_takeoff(self) -> None:
        """ConfigError (exit 2) unless the simulated take-off point obeys the take-off rule
        that the agent applies before arming: in the field or within
        ``[area] takeoff_distance_m`` of it."""
        m = self.mission
        if m.home is None:
            return  # a box flown about the take-off point
        t = self.takeoff
        try:
            n, e, _ = LocalFrame(m.home).to_ned(t)
        except ConfigError as exc:
            raise ConfigError(f"simulated take-off point: {exc}") from exc
        off = offset_from_field(m.area.shape, n, e)
        if off is None or off.distance_m <= m.area.takeoff_distance_m:
            return
        src = ("--sim-takeoff" if self.takeoff_override else
               {"sim": "[sim] home", "area": "[area] home",
                "default": "the default sim home"}[m.sim.home_from])
        fix = ("give a point within reach" if self.takeoff_override else
               "remove [sim] home (it defaults to [area] home, the field's planned take-off "
               "point) or move it" if m.sim.home_from == "sim" else "set [sim] home")
        raise ConfigError(
            f"{src} {t.lat_deg:.7f}, {t.lon_deg:.7f}: "
            + off.describe("the simulated take-off point")
            + f", farther than [area] takeoff_distance_m = {m.area.takeoff_distance_m:g} m "
            f"from the field ([area] home {m.home.lat_deg:.7f}, {m.home.lon_deg:.7f}): {fix}")

    def argv(self) -> list[str]:
        m, s = self.mission, self.mission.sim
        c, t = self.world_center, self.takeoff
        args = [sys.executable, "-m", "sim_vehicle", "--bind", "127.0.0.1:0",
                "--out", f"udp:127.0.0.1:{self.out_port}", "--seed", str(self.seed),
                "--speedup", repr(self.speedup), "--resolution", repr(s.resolution_m_px),
                "--map-size", str(self.map_size_px()), "--visibility", repr(s.theta),
                "--hfov", repr(m.camera.hfov_deg), "--autopilot", self.autopilot,
                "--home", f"{c.lat_deg!r},{c.lon_deg!r},{c.alt_m!r}",
                # the simulated battery lasts the mission vehicle's endurance in hover
                "--param", f"SIM_BAT_DRAIN={s.battery_wear / m.vehicle.endurance_s!r}",
                # a person swaps the battery between sorties (fly's sortie wait)
                "--param", f"SIM_BAT_SWAP_S={s.battery_swap_s!r}"]
        if self.lockstep:
            args += ["--lockstep"]
        if s.realism != "off":
            args += ["--realism", s.realism]
        for key, value in s.effects:  # [sim] gps_noise_m = 0.5 -> --gps-noise 0.5
            flag = _EFFECT_FLAGS[key]
            args += [flag, repr(value)]
        if (t.lat_deg, t.lon_deg) != (c.lat_deg, c.lon_deg):
            args += ["--takeoff", f"{t.lat_deg!r},{t.lon_deg!r}"]
        if s.image_mode != "gray":
            args += ["--image-mode", s.image_mode]
        if s.map_png:
            args += ["--map", s.map_png]
        elif s.abundance > 0:
            args += ["--abundance", repr(s.abundance)]
        if self.loss > 0:
            args += ["--loss", repr(self.loss)]
        if self.log_dir is not None:
            args += ["--log", str(self.log_dir / "sim.tlog")]
        for url in self.gcs:
            args += ["--gcs", url]
        return args + list(self.extra_args)

    def map_size_px(self) -> int:
        """The simulated map's side: the mission's, grown to cover a boundary field."""
        return sim_map_size_px(self.mission)

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    def world(self) -> SimWorld:
        """The simulator's world, recomputed once."""
        if self._world is None:
            self._world = sim_world(self.mission, self.seed)
        return self._world

    async def __aenter__(self) -> SimProcess:
        self.world().check_area(self.mission.area)
        self.check_takeoff()
        stderr: Any = asyncio.subprocess.DEVNULL
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self._stderr = (self.log_dir / "sim.stderr").open("wb")
            stderr = self._stderr
        try:
            self.proc = await asyncio.create_subprocess_exec(
                *self.argv(), stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
                stderr=stderr, start_new_session=True,
                preexec_fn=_pdeathsig if sys.platform == "linux" else None)
        except OSError as exc:
            raise VehicleError(f"cannot start sim-vehicle: {exc}") from exc
        assert self.proc.stdout is not None
        try:
            async with asyncio.timeout(self.ready_timeout_s):
                line = await self.proc.stdout.readline()
        except TimeoutError:
            await self.stop()
            raise VehicleError(f"sim-vehicle printed no ready line within "
                               f"{self.ready_timeout_s:.0f} s") from None
        try:
            rec = json.loads(line.decode() or "{}")
        except ValueError:
            rec = {}
        if rec.get("event") != "ready":
            await self.stop()
            err = ""
            if self.log_dir is not None:
                with contextlib.suppress(OSError):
                    err = (self.log_dir / "sim.stderr").read_text()[-500:].strip()
            raise VehicleError(f"sim-vehicle did not start: {line.decode().strip() or err}")
        self.ready = rec
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    async def stop(self) -> None:
        p = self.proc
        if p is None:
            return
        if p.returncode is None:
            for sig, wait_s in ((signal.SIGINT, 5.0), (signal.SIGTERM, 3.0),
                                (signal.SIGKILL, 3.0)):
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(sig)
                try:
                    async with asyncio.timeout(wait_s):
                        await p.wait()
                    break
                except TimeoutError:
                    continue
        if p.stdout is not None:
            with contextlib.suppress(Exception):
                rest = await asyncio.wait_for(p.stdout.read(), 1.0)
                for ln in rest.decode(errors="replace").splitlines():
                    with contextlib.suppress(ValueError):
                        rec = json.loads(ln)
                        if isinstance(rec, dict) and rec.get("event") == "stopped":
                            self.final = rec
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None
        self.proc = None
