"""``fly --sim`` of a sampling job in battery sorties: the plan's split flown with the
simulator's battery swap between them, the battery read in flight bringing a sortie back
early, and ``--resume`` of a run killed (SIGKILL) or interrupted (Ctrl-C) mid-job: every cell
recorded exactly once, the records before the stop kept as they were."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

from tests.agent.conftest import REPO, fly_cmd, pid_alive, run_fly
from tests.agent.test_sampling_flight import _mission


def _events(out: Path) -> list[dict[str, Any]]:
    return [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines() if ln]


def _rows(out: Path) -> list[dict[str, str]]:
    """The visited cells' rows of samples.csv (it has one per cell of the plan)."""
    with (out / "samples.csv").open() as fh:
        return [r for r in csv.DictReader(fh) if r["status"] not in ("pending", "not_visited")]


def _tuned(tmp: Path, *, endurance_s: float, wear: float = 1.0) -> Path:
    p = _mission(tmp, endurance_s=endurance_s)
    text = p.read_text().replace("speedup = 40.0", f"speedup = 40.0\nbattery_wear = {wear}")
    p.write_text(text)
    return p


def _check_job(out: Path, n_cells: int = 3) -> list[dict[str, str]]:
    rows = _rows(out)
    assert sorted(r["cell"] for r in rows) == [f"G{i:03d}" for i in range(1, n_cells + 1)]
    assert len({r["id"] for r in rows}) == len(rows)  # every cell once, no id twice
    assert len({r["sample_id"] for r in rows}) == len(rows)  # no bag id twice
    assert len({r["date"] for r in rows}) == 1  # a resume keeps the job's date
    s = json.loads((out / "summary.json").read_text())["sampling"]
    assert s["battery"]["min_pct"] >= s["battery"]["reserve_pct"]  # never below the reserve
    return rows


def test_three_sorties_with_battery_swaps_in_one_command(tmp_path: Path) -> None:
    mission = _tuned(tmp_path, endurance_s=250.0)  # one cell per battery (plan: 3 sorties)
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(mission), "--out", str(out), "--no-live",
                timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    ev = _events(out)
    starts = [e for e in ev if e["event"] == "sortie_start"]
    assert [e["labels"] for e in starts] == [["G001"], ["G002"], ["G003"]]
    swaps = [e for e in ev if e["event"] == "battery_swapped"]
    assert len(swaps) == 2 and all(e["battery_pct"] >= 95 for e in swaps)
    assert sum(e["event"] == "battery_return" for e in ev) == 0
    rows = _check_job(out)
    assert [r["sortie"] for r in rows] == ["1", "2", "3"]
    s = json.loads((out / "summary.json").read_text())
    assert s["landed"] is True and s["sim"]["final"]["armed"] is False
    assert [e["action"] for e in ev if e["event"] == "end_action"] == ["none (landed)"]
    assert sum(r["status"] == "sampled" for r in rows) == 2  # the pond cell has no soil
    assert "sorties      3 flown, 2 battery swaps, 0 early returns; lowest battery" in r.stdout


def test_the_battery_in_flight_ends_a_sortie_early(tmp_path: Path) -> None:
    # The plan fits one battery (3 cells, 490 s of 520 s usable), but the simulated battery
    # is worn: it drains 5 times faster (the job takes about 150 s of vehicle time, a worn
    # battery about 130 s to its reserve). The battery check must bring it back early.
    mission = _tuned(tmp_path, endurance_s=650.0, wear=5.0)
    ok = run_fly("--mission", str(mission), "--dry-run", "--json")
    assert json.loads(ok.stdout)["sampling"]["batteries"] == 1
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(mission), "--out", str(out), "--no-live",
                timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    ev = _events(out)
    assert any(e["event"] == "battery_return" for e in ev)
    assert sum(e["event"] == "sortie_start" for e in ev) >= 2
    _check_job(out)


def _kill_when(proc: subprocess.Popen[str], out: Path, pred: Any, limit_s: float = 120.0
               ) -> None:
    end = time.monotonic() + limit_s
    while time.monotonic() < end and proc.poll() is None:
        if (out / "events.jsonl").is_file() and any(pred(e) for e in _events(out)):
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
            return
        time.sleep(0.05)
    raise AssertionError("the moment to kill the agent never came")


def _stop_sim(out: Path) -> None:
    """The simulator the killed agent started is left running: stop it by its PID."""
    for e in _events(out):
        if e["event"] == "sim_started" and pid_alive(e["pid"]):
            os.kill(e["pid"], signal.SIGKILL)




@pytest.mark.parametrize("moment", ["transit", "search", "found", "battery swap"])
def test_resume_after_sigkill_flies_each_cell_once(tmp_path: Path, moment: str) -> None:
    mission = _tuned(tmp_path, endurance_s=250.0)
    out = tmp_path / "run"
    preds = {
        "transit": lambda e: e["event"] == "cell_start" and e["id"] == 2,
        "search": lambda e: e["event"] == "step" and e["step"] >= 28,
        "found": lambda e: e["event"] == "step" and e.get("found") is True,
        "battery swap": lambda e: e["event"] == "battery_swap_wait",
    }
    proc = subprocess.Popen(fly_cmd("--sim", "--mission", str(mission), "--out", str(out),
                                    "--no-live"), cwd=REPO, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
    try:
        _kill_when(proc, out, preds[moment])
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        _stop_sim(out)
    before = {r["cell"]: r for r in _rows(out)} if (out / "samples.csv").is_file() else {}
    r = run_fly("--sim", "--resume", str(out), "--no-live", timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = _check_job(out)
    for row in rows:  # a final record from before the kill is kept as it was
        old = before.get(row["cell"])
        if old is not None and old["status"] in ("sampled", "not_found"):
            assert row == old
    ev = _events(out)
    [res] = [e for e in ev if e["event"] == "resumed_run"]
    flown = [e["cell"] for e in ev[ev.index(res):] if e["event"] == "cell_end"]
    done = {c for c, o in before.items() if o["status"] in ("sampled", "not_found")}
    assert not done & set(flown)  # nothing sampled twice
    steps = [e["step"] for e in ev if e["event"] == "step"]
    assert len(steps) == len(set(steps))  # the images' numbering goes on
    assert (out / "flight-resume1.tlog").is_file()


def test_ctrl_c_in_the_second_sortie_then_resume(tmp_path: Path) -> None:
    mission = _tuned(tmp_path, endurance_s=250.0)
    out = tmp_path / "run"
    proc = subprocess.Popen(fly_cmd("--sim", "--mission", str(mission), "--out", str(out),
                                    "--no-live"), cwd=REPO, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end and proc.poll() is None:
            if (out / "events.jsonl").is_file() and any(
                    e["event"] == "sortie_start" and e["sortie"] == 2 for e in _events(out)):
                proc.send_signal(signal.SIGINT)
                break
            time.sleep(0.05)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130
    before = {r["cell"]: r for r in _rows(out)}
    assert list(before) == ["G001"]
    r = run_fly("--sim", "--resume", str(out), "--no-live", timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = _check_job(out)
    assert rows[0] == before["G001"]
    assert [int(r["sortie"]) for r in rows[1:]] == [2, 3]  # sortie numbers go on


def test_on_a_vehicle_the_operator_confirms_the_swap(tmp_path: Path, mqtt_broker: Any) -> None:
    """``--confirm-swap`` (a vehicle's default) with the simulator: the charged battery is not
    enough, the next sortie waits for MQTT ``continue``; without it the swap times out and
    the run ends on the ground, to be resumed."""
    import asyncio

    import aiomqtt

    mission = _tuned(tmp_path, endurance_s=250.0)
    mission.write_text(mission.read_text().replace("takeoff_timeout_s = 90.0",
                                                   "takeoff_timeout_s = 90.0\n"
                                                   "swap_timeout_s = 6.0"))
    out = tmp_path / "run"

    async def main() -> tuple[int, list[str]]:
        seen: list[str] = []
        async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
            await c.subscribe("uav-soil/field1/event", qos=1)
            proc = await asyncio.create_subprocess_exec(
                *fly_cmd("--sim", "--confirm-swap", "--mission", str(mission), "--mqtt",
                         mqtt_broker.url, "--out", str(out), "--no-live"),
                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.DEVNULL)
            try:
                async with asyncio.timeout(150):
                    async for m in c.messages:
                        p = json.loads(m.payload)
                        seen.append(p.get("event"))
                        if p.get("event") == "battery_swap_wait" and p["sortie"] == 1:
                            await asyncio.sleep(2.0)  # the battery is swapped by then
                            await c.publish("uav-soil/field1/cmd", b"continue", qos=1)
                        if p.get("event") == "battery_swap_timeout":
                            break
                stdout, _ = await asyncio.wait_for(proc.communicate(), 60)
                seen.append(stdout.decode())
                return proc.returncode or 0, seen
            finally:
                if proc.returncode is None:
                    proc.kill()
                    await proc.wait()

    code, seen = asyncio.run(main())
    assert code == 1
    assert f"--resume {out}" in seen[-1]  # the report says how to go on
    ev = _events(out)
    [sw] = [e for e in ev if e["event"] == "battery_swapped"]
    assert sw["confirmed"] is True and sw["waited_wall_s"] >= 2.0
    assert sum(e["event"] == "battery_swap_wait" for e in ev) == 2
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "swap_timeout" and s["landed"] is True
    rows = _rows(out)
    assert [r["cell"] for r in rows] == ["G001", "G002"]
    r = run_fly("--sim", "--resume", str(out), "--no-live", timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    assert [x["cell"] for x in _check_job(out)] == ["G001", "G002", "G003"]


def test_resume_refuses_what_it_cannot_go_on_with(tmp_path: Path) -> None:
    r = run_fly("--sim", "--resume", str(tmp_path / "nowhere"), timeout=60)
    assert r.returncode == 2 and "no such run folder" in r.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    r = run_fly("--sim", "--resume", str(empty), timeout=60)
    assert r.returncode == 2 and "no copy of the mission" in r.stderr
    r = run_fly("--sim", "--resume", str(empty), "--out", str(tmp_path / "x"), timeout=60)
    assert r.returncode == 2 and "leave out --mission, --out" in r.stderr
    # a finished job: nothing left, nothing flown
    mission = _tuned(tmp_path, endurance_s=3000.0)
    out = tmp_path / "run"
    assert run_fly("--sim", "--mission", str(mission), "--out", str(out), "--no-live",
                   timeout=240).returncode == 0
    before = (out / "samples.csv").read_text()
    r = run_fly("--sim", "--resume", str(out), timeout=60)
    assert r.returncode == 2 and "nothing is left to fly" in r.stderr
    assert (out / "samples.csv").read_text() == before
    # a record that cannot be read is one clear error, not a traceback
    (out / "samples.geojson").write_text("{not json")
    r = run_fly("--sim", "--resume", str(out), timeout=60)
    assert r.returncode == 2 and "samples.geojson cannot be read" in r.stderr
    assert "Traceback" not in r.stderr
