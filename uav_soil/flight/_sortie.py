"""Battery sorties of a sampling flight: the battery in flight, the swap on the ground, resume.

* :class:`BatteryGuard` reads the vehicle's ``battery_remaining`` (SYS_STATUS or
  BATTERY_STATUS, percent) as flight time left on the mission's endurance (a full battery is
  ``[vehicle] endurance_s``) and tells, before a cell and before every search step, whether
  what is left still covers the rest and the way back to the take-off point plus the
  reserve; when it does not, the sortie ends early and the cell goes to the next one.
* :func:`wait_swap`: on the ground between sorties, disarmed, until the battery reads
  ``[vehicle] charged_pct`` and (on a real vehicle) the operator says go: Enter at the
  terminal or MQTT ``continue``; ``[vehicle] swap_timeout_s`` ends the run on the ground.
* :func:`load_resume`: the records of an interrupted run, so ``fly --resume RUN_DIR`` flies
  only the cells without a record (and re-flies those whose on_found action never ended).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uav_soil.errors import ConfigError

if TYPE_CHECKING:
    from uav_soil.field.budget import SamplingBudget
    from uav_soil.field.sampling import SamplingPlan
    from uav_soil.flight._flight import _Flight
    from uav_soil.records._samples import SampleRecord

__all__ = ["BatteryGuard", "BatteryLow", "ResumeState", "SwapTimeout", "load_resume",
           "wait_swap"]

DONE_STATUSES = ("sampled", "not_found")
"""A cell with a record in one of these is not flown again on resume."""


class BatteryLow(Exception):
    """What is left would not cover the way back plus the reserve: end the sortie."""


class SwapTimeout(Exception):
    """The battery was not swapped (or not confirmed) within ``swap_timeout_s``."""


class BatteryGuard:
    """Flight time left from the battery's charge, against what the sortie still needs."""

    def __init__(self, flight: _Flight, plan: SamplingPlan, budget: SamplingBudget,
                 step_s: float) -> None:
        self.flight = flight
        self.plan = plan
        self.budget = budget
        self.step_s = step_s
        """The worst case of one search step, seconds."""
        v = flight.m.vehicle
        self.endurance_s = v.endurance_s
        self.reserve_s = v.endurance_s * v.reserve_fraction
        self.min_pct = math.inf
        """The lowest charge read while armed."""
        self.early_returns = 0
        self.cell_id = 0
        """The cell being searched (its way back counts from there)."""

    def on_message(self, m: Any) -> None:
        """A link listener: the lowest charge read while armed, from every battery report
        (the telemetry's parse comes first, so ``battery_pct`` is this message's)."""
        if m.get_type() in ("SYS_STATUS", "BATTERY_STATUS"):
            tel = self.flight.v.tel
            if tel.armed and math.isfinite(tel.battery_pct):
                self.min_pct = min(self.min_pct, tel.battery_pct)

    def left_s(self) -> float:
        """Flight time left over the reserve, seconds (inf when the vehicle reports none)."""
        tel = self.flight.v.tel
        pct = tel.battery_pct
        if not math.isfinite(pct):
            return math.inf
        if tel.armed:
            self.min_pct = min(self.min_pct, pct)
        return pct / 100.0 * self.endurance_s - self.reserve_s

    def _back_s(self, cell_id: int, from_ne: tuple[float, float]) -> float:
        """From ``from_ne`` through the cell's sample point to the take-off point and down:
        an in-field way (the plan's distance home from the cell)."""
        c = self.plan.cells[cell_id - 1]
        b = self.budget
        return ((math.dist(from_ne, (c.north_m, c.east_m)) + self.plan.home_dist_m[cell_id - 1])
                / b.horizontal_m_s + b.landing_s)

    def covers_cell(self, cell_id: int) -> tuple[bool, float, float]:
        """Before flying to a cell: its whole search budget, the found action and the way
        back fit in what is left. Returns (fits, left_s, needed_s)."""
        tel, b = self.flight.v.tel, self.budget
        here = (tel.north_m, tel.east_m)
        c = self.plan.cells[cell_id - 1]
        need = (math.dist(here, (c.north_m, c.east_m)) / b.horizontal_m_s
                + b.search_s_per_cell + b.found_s_per_cell + self._back_s(cell_id, (
                    c.north_m, c.east_m)))
        left = self.left_s()
        return left >= need, left, need

    def check_step(self) -> None:
        """Before a search step: one more step, the found action and the way back must fit;
        else :class:`BatteryLow` (the cell stays unsampled, for the next sortie)."""
        if not self.cell_id:
            return
        tel = self.flight.v.tel
        need = (self.step_s + self.budget.found_s_per_cell
                + self._back_s(self.cell_id, (tel.north_m, tel.east_m)))
        left = self.left_s()
        if left < need:
            raise BatteryLow(f"battery {tel.battery_pct:.0f} %: {left:.0f} s over the reserve, "
                             f"{need:.0f} s needed for a step and the way back")


async def wait_swap(flight: _Flight, *, confirm: bool, sortie: int) -> dict[str, Any]:
    """On the ground, disarmed: wait until the battery reads charged and, when ``confirm``,
    the operator's go-ahead (Enter at the terminal, MQTT ``continue``). The vehicle's guard
    runs throughout (a foreign mode or a link loss still ends everything); Ctrl-C
    interrupts. Returns what was waited for; :class:`SwapTimeout` after ``swap_timeout_s``."""
    v, m, control = flight.v, flight.m, flight.control
    control.proceed.clear()
    need_pct = m.vehicle.charged_pct
    t0 = time.monotonic()
    end = t0 + m.vehicle.swap_timeout_s
    flight.events.emit("battery_swap_wait", sortie=sortie, battery_pct=v.tel.battery_pct,
                       charged_pct=need_pct, confirm=confirm,
                       timeout_s=m.vehicle.swap_timeout_s)
    stdin_reader = False
    if confirm:
        sys.stderr.write(f"\nsortie {sortie} landed: swap the battery, then press Enter "
                         "(or send MQTT continue)\n")
        sys.stderr.flush()
        loop = asyncio.get_running_loop()
        with contextlib.suppress(Exception):
            if sys.stdin is not None and sys.stdin.isatty():
                def _key() -> None:
                    sys.stdin.readline()
                    control.proceed.set()
                loop.add_reader(sys.stdin.fileno(), _key)
                stdin_reader = True
    try:
        while True:
            pct = v.tel.battery_pct
            charged = math.isfinite(pct) and pct >= need_pct
            if charged and (control.proceed.is_set() or not confirm):
                break
            if time.monotonic() > end:
                raise SwapTimeout(
                    f"sortie {sortie + 1}: no battery swap within {m.vehicle.swap_timeout_s:.0f}"
                    f" s (battery {pct:.0f} %, needs {need_pct:.0f} %"
                    + ("; operator go-ahead " + ("given" if control.proceed.is_set()
                                                 else "not given") if confirm else "") + ")")
            if control.interrupt.is_set() or control.abort.is_set():
                flight._check_control()
            await v.sleep(0.05)  # its guard: a takeover, a link loss, Ctrl-C
    finally:
        if stdin_reader:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(sys.stdin.fileno())
    out = {"sortie": sortie, "battery_pct": v.tel.battery_pct,
           "waited_wall_s": round(time.monotonic() - t0, 3),
           "confirmed": control.proceed.is_set()}
    flight.events.emit("battery_swapped", **out)
    control.proceed.clear()
    return out


@dataclass(frozen=True, kw_only=True)
class ResumeState:
    """What an interrupted run left: its records, the mission copy to fly, the counters to
    continue."""

    run_dir: Path
    """The run folder resumed (written to again)."""
    mission_file: Path
    """The run's own copy of its mission."""
    records: tuple[SampleRecord, ...]
    """Every record of ``samples.geojson``, in the order written."""
    last_sortie: int
    """The highest sortie number among the records (0: none)."""
    steps: int
    """Search steps taken so far (the images' numbering continues after them)."""
    resumes: int
    """How many times the run was resumed before this one."""

    @property
    def done(self) -> frozenset[int]:
        """Cells (tour ids) whose record is final: not flown again."""
        return frozenset(r.id for r in self.records if r.status in DONE_STATUSES)


def load_resume(run_dir: str | Path) -> ResumeState:
    """Read a run folder for ``fly --resume``; anything missing or unreadable is one
    ConfigError naming the file."""
    from uav_soil.records._events import read_events
    from uav_soil.records._samples import load_records

    rd = Path(run_dir)
    if not rd.is_dir():
        raise ConfigError(f"--resume {rd}: no such run folder")
    summary: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError):
        summary = json.loads((rd / "summary.json").read_text(encoding="utf-8"))
    mf = summary.get("mission_file")
    mission_file = rd / mf if isinstance(mf, str) and not Path(mf).is_absolute() else None
    if mission_file is None or not mission_file.is_file():
        copies = sorted((rd / "mission").glob("*.toml"))  # a run killed before its summary
        if len(copies) != 1:
            raise ConfigError(f"--resume {rd}: no copy of the mission in {rd / 'mission'} "
                              f"({len(copies)} .toml files): was it written by uav-soil fly?")
        mission_file = copies[0]
    path = rd / "samples.geojson"
    # killed before the take-off: nothing recorded yet; else the records as written, which
    # the resumed SampleLog keeps unchanged (ids, the job's date) and appends to
    try:
        records = load_records(rd) if path.exists() else []
    except ConfigError as exc:
        raise ConfigError(f"--resume {exc}") from exc
    ids = [r.id for r in records]
    if len(ids) != len(set(ids)):
        raise ConfigError(f"--resume {rd}: {path.name} has a cell recorded twice")
    evs, _ = read_events(rd / "events.jsonl") if (rd / "events.jsonl").is_file() else ([], 0)
    steps = max((int(e.get("step", 0)) for e in evs if e.get("event") == "step"), default=0)
    resumes = sum(1 for e in evs if e.get("event") == "resumed_run")
    return ResumeState(run_dir=rd, mission_file=mission_file, records=tuple(records),
                       last_sortie=max((r.sortie for r in records), default=0), steps=steps,
                       resumes=resumes)
