"""The sampler's time at a found point: a dwell, a hook command, an MQTT confirmation; and
the further cores of a composite sample (``[sampling] cores_per_sample``).

``[on_found] dwell_s`` holds on the ground after landing to sample (or over the point when
hovering) by the vehicle's clock; ``command`` runs a shell command that gets the sample's
record as JSON on stdin and says the sample is taken by exiting 0, within
``command_timeout_s`` (then it is killed, its process group with it); ``confirm = "mqtt"``
waits for the MQTT command ``sample_done`` within ``confirm_timeout_s``. The vehicle's guard
runs throughout: a takeover, a link loss or Ctrl-C still end everything (a running command
is killed first).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import signal
import time
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

import numpy as np

from uav_soil.flight._planner import FlightPlanner
from uav_soil.vehicle._targets import Setpoint

if TYPE_CHECKING:
    from uav_soil.field.sampling import Cell
    from uav_soil.flight._flight import _Flight
    from uav_soil.records._samples import SampleRecord

__all__ = ["EndJob", "hold", "land_here", "next_core", "no_dwell", "run_hook", "sampler_time",
           "take_off_again", "vehicle_latlon"]

_HOVER_WALL_S = 60.0
"""Upper bound of a hold in wall seconds beyond its own length (a vehicle clock that does
not advance)."""


class EndJob(Exception):
    """A sample was not confirmed and ``on_timeout = "rtl"``: the job ends and returns."""


async def run_hook(flight: _Flight, command: str, record: dict[str, Any],
                   timeout_s: float) -> str | None:
    """Run ``command`` with ``record`` as JSON on stdin; None when it exits 0, else why not."""
    proc = await asyncio.create_subprocess_shell(
        command, stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE, start_new_session=True)
    task = asyncio.create_task(proc.communicate(json.dumps(record).encode() + b"\n"))
    end = time.monotonic() + timeout_s
    try:
        while not task.done():
            if time.monotonic() > end:
                flight.events.emit("sampler_command", exit_code=None, timeout=True)
                return f"sampler command: no answer within {timeout_s:g} s"
            await flight.v.sleep(0.05)  # its guard: a takeover, a link loss, Ctrl-C
        out, err = task.result()
    finally:
        if proc.returncode is None:  # ours: its whole session, so a shell's child too
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            with contextlib.suppress(Exception):
                await asyncio.wait_for(proc.wait(), 5.0)
        if not task.done():
            task.cancel()
            with contextlib.suppress(BaseException):
                await task
    code = proc.returncode
    flight.events.emit("sampler_command", exit_code=code, timeout=False,
                       stdout=out.decode(errors="replace")[-500:],
                       stderr=err.decode(errors="replace")[-500:])
    return None if code == 0 else f"sampler command exited {code}"


async def _confirmation(flight: _Flight, timeout_s: float, cell: str) -> str | None:
    """Wait for MQTT ``sample_done``; None when it came, else why not."""
    control = flight.control
    flight.events.emit("sample_done_wait", cell=cell, timeout_s=timeout_s)
    end = time.monotonic() + timeout_s
    while not control.sample_done.is_set():
        if time.monotonic() > end:
            return f"no sample_done confirmation within {timeout_s:g} s"
        await flight.v.sleep(0.05)
    control.sample_done.clear()
    flight.events.emit("sample_done", cell=cell)
    return None


async def sampler_time(flight: _Flight, rec: SampleRecord, hold: Any) -> str | None:
    """Dwell (``hold(flight, seconds)``), then the command, then the confirmation; None
    when the sample is done, else why not (the first that failed)."""
    spec = flight.m.sampler
    flight.control.sample_done.clear()  # a confirmation counts only for this sample
    if spec.dwell_s > 0:
        flight.phase = "sampling"
        await hold(flight, spec.dwell_s)
    if spec.command:
        flight.phase = "sampler"
        why = await run_hook(flight, spec.command, asdict(rec), spec.command_timeout_s)
        if why is not None:
            return why
    if spec.confirm == "mqtt":
        flight.phase = "confirm"
        return await _confirmation(flight, spec.confirm_timeout_s, rec.cell)
    return None


# -- on the ground and over the point -------------------------------------------------------

async def hold(flight: _Flight, seconds: float) -> None:
    """Hold the current target for ``seconds`` of the vehicle's clock (bounded in wall)."""
    tel, v = flight.v.tel, flight.v
    t0 = tel.time_boot_ms
    end = time.monotonic() + _HOVER_WALL_S + seconds
    while (tel.time_boot_ms - t0) & 0xFFFFFFFF < seconds * 1000.0 and time.monotonic() < end:
        await v.sleep(0.05)  # its guard raises on Ctrl-C, an abort or a takeover


async def no_dwell(flight: _Flight, seconds: float) -> None:
    """Hovering: the dwell was the hold over the point."""


def vehicle_latlon(flight: _Flight, north_m: float, east_m: float) -> tuple[float, float]:
    """The vehicle's last GLOBAL_POSITION_INT; the field-frame point converted only when the
    vehicle has sent none (it always has once ready)."""
    tel = flight.v.tel
    if math.isfinite(tel.lat_deg) and math.isfinite(tel.lon_deg):
        return tel.lat_deg, tel.lon_deg
    frame = flight.v.frame
    assert frame is not None
    g = frame.to_geodetic(north_m, east_m)
    return g.lat_deg, g.lon_deg


async def land_here(flight: _Flight) -> tuple[float, float]:
    """Land where the vehicle is and wait until disarmed (expected, not a takeover)."""
    v, tel = flight.v, flight.v.tel
    flight.phase = "landing"
    await v.land_to_sample(flight.m.vehicle.takeoff_timeout_s)
    return vehicle_latlon(flight, tel.north_m, tel.east_m)


async def take_off_again(flight: _Flight, height_m: float) -> None:
    """Arm and climb to ``height_m`` where the vehicle stands, then stream setpoints."""
    v, tel, timeout_s = flight.v, flight.v.tel, flight.m.vehicle.takeoff_timeout_s
    flight.phase = "takeoff"
    # As the first take-off: no target streams until airborne (arm_and_takeoff pauses the
    # stream; ArduCopter drops a GUIDED take-off for a target that arrives on the ground).
    here = flight.pl.clamp(Setpoint(tel.north_m, tel.east_m, -height_m,
                                    flight.m.search.yaw_deg))[0]
    await v.arm_and_takeoff(height_m, timeout_s)
    await v.start_setpoints(here)


# -- the further cores of a composite ---------------------------------------------------

_CORE_BEARINGS_DEG = tuple(range(0, 360, 45))


async def next_core(flight: _Flight, cell: Cell, taken: tuple[tuple[float, float], ...],
                    height_m: float, budget: int, rng: np.random.Generator,
                    remembered: list[tuple[float, float]]) -> bool:
    """A further core of a composite: look at spots ``core_spacing_m`` and twice that from
    the first core (eight bearings each), at the height the first was found, one image each,
    until one passes the found criteria at least that far from every core taken (the
    vehicle is then over it), or ``budget`` images are spent."""
    m = flight.m
    sp = m.sampling.core_spacing_m
    pl = FlightPlanner(m, cell=cell, rng=rng, remembered_px=tuple(remembered),
                       taken_ne=taken, spacing_m=sp)
    steps0 = flight.stats.steps
    n0, e0 = taken[0]
    for ring in (1, 2):
        for b in _CORE_BEARINGS_DEG:
            if flight.stats.steps - steps0 >= budget:
                return False
            a = math.radians(b)
            cand = Setpoint(n0 + ring * max(sp, 0.5) * math.cos(a),
                            e0 + ring * max(sp, 0.5) * math.sin(a), -height_m,
                            m.search.yaw_deg)
            if any(math.dist((cand.north_m, cand.east_m), t) < sp for t in taken):
                continue
            there, clamped = pl.clamp(cand)
            if clamped and math.dist((there.north_m, there.east_m),
                                     (cand.north_m, cand.east_m)) > 0.5:
                continue  # outside the cell or the margin
            flight.pl = pl
            await flight.move_to(there)
            if await flight.search(1):
                return True
    return False
