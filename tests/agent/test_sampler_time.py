"""The sampler's time at each sample (``[on_found] dwell_s``, ``command``, ``confirm``), flown
with ``fly --sim`` over the three-cell test field (soil in the west and east cells)."""

from __future__ import annotations

import asyncio
import csv
import json
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.agent.conftest import fly_cmd, run_fly
from tests.agent.test_sampling_flight import _mission


def _with_on_found(tmp: Path, extra: str) -> Path:
    p = _mission(tmp)
    p.write_text(p.read_text().replace('action = "land"', 'action = "land"\n' + extra))
    return p


def _rows(out: Path) -> dict[str, dict[str, str]]:
    with (out / "samples.csv").open() as fh:
        return {r["cell"]: r for r in csv.DictReader(fh)}


def _ground_stretches_s(out: Path) -> list[float]:
    """Vehicle seconds of each disarmed stretch between two armed ones (track.csv)."""
    with (out / "track.csv").open() as fh:
        rows = [(float(r["t_vehicle_s"]), r["armed"] == "1") for r in csv.DictReader(fh)]
    out_s, start, was = [], None, False
    for t, armed in rows:
        if was and not armed:
            start = t
        elif armed and not was and start is not None:
            out_s.append(t - start)
        was = armed
    return out_s


def test_dwell_and_a_hook_that_says_done_or_not(tmp_path: Path) -> None:
    hook = tmp_path / "hook.py"
    log = tmp_path / "hook.log"
    hook.write_text(
        "import json, sys\n"
        "r = json.load(sys.stdin)\n"
        f"open({str(log)!r}, 'a').write(r['cell'] + ' ' + r['status'] + '\\n')\n"
        "sys.exit(3 if r['cell'] == 'G003' else 0)\n")
    mission = _with_on_found(tmp_path, f'dwell_s = 20.0\ncommand = "{sys.executable} {hook}"')
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(mission), "--out", str(out), "--no-live",
                timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = _rows(out)
    assert rows["G002"]["status"] == "sampled"
    assert rows["G003"]["status"] == "not_confirmed"
    assert "sampler command exited 3" in rows["G003"]["notes"]
    assert rows["G001"]["status"] == "not_found"
    # the hook got each sample's record on stdin, once, in the order flown
    assert log.read_text().split("\n")[:-1] == ["G002 found", "G003 found"]
    # on the ground at each sample at least the dwell (vehicle clock)
    ground = _ground_stretches_s(out)
    assert len(ground) >= 2 and all(g >= 20.0 for g in ground[:2]), ground
    ev = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    assert [e["exit_code"] for e in ev if e["event"] == "sampler_command"] == [0, 3]


def test_mqtt_confirmation_given_then_missing_ends_the_job(tmp_path: Path,
                                                          mqtt_broker: Any) -> None:
    import aiomqtt

    mission = _with_on_found(tmp_path, 'confirm = "mqtt"\nconfirm_timeout_s = 3.0\n'
                             'on_timeout = "rtl"')
    out = tmp_path / "run"
    no_mqtt = run_fly("--sim", "--mission", str(mission), "--out", str(out), timeout=60)
    assert no_mqtt.returncode == 2 and "on_found.confirm" in no_mqtt.stderr

    async def main() -> int:
        async with aiomqtt.Client(mqtt_broker.host, mqtt_broker.port) as c:
            await c.subscribe("uav-soil/field1/event", qos=1)
            proc = await asyncio.create_subprocess_exec(
                *fly_cmd("--sim", "--mission", str(mission), "--mqtt", mqtt_broker.url,
                         "--out", str(out), "--no-live"),
                stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
            waits = 0
            try:
                async with asyncio.timeout(150):
                    async for m in c.messages:
                        p = json.loads(m.payload)
                        if p.get("event") == "sample_done_wait":
                            waits += 1
                            if waits == 1:  # the first sample confirmed, the second not
                                await c.publish("uav-soil/field1/cmd", b"sample_done", qos=1)
                        if p.get("event") == "job_ended":
                            break
                return await asyncio.wait_for(proc.wait(), 60)
            finally:
                if proc.returncode is None:
                    proc.kill()
                    await proc.wait()

    code = asyncio.run(main())
    assert code == 0
    rows = _rows(out)
    assert rows["G002"]["status"] == "sampled"
    assert rows["G003"]["status"] == "not_confirmed"
    assert "no sample_done confirmation within 3 s" in rows["G003"]["notes"]
    ev = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    assert any(e["event"] == "job_ended" for e in ev)
    assert [e["action"] for e in ev if e["event"] == "end_action"] == ["rtl"]


def test_a_composite_of_cores_at_distinct_spots(tmp_path: Path) -> None:
    import math

    from uav_soil.frames import GeoPoint, LocalFrame
    from uav_soil.mission._mission import load_mission
    from uav_soil.plan import sampling_budget

    mission = _mission(tmp_path)
    text = mission.read_text().replace("max_steps_per_sample = 25",
                                       "max_steps_per_sample = 25\ncores_per_sample = 2\n"
                                       "core_spacing_m = 4.0")
    mission.write_text(text)
    two = sampling_budget(load_mission(mission))
    single = tmp_path / "single"
    single.mkdir()
    one = sampling_budget(load_mission(_mission(single)))
    assert two.search_s_per_cell == 2 * one.search_s_per_cell  # every core in the worst case
    out = tmp_path / "run"
    r = run_fly("--sim", "--mission", str(mission), "--out", str(out), "--no-live",
                timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = _rows(out)
    frame = LocalFrame(GeoPoint(47.397742, 8.545594, 488.0))
    for label in ("G002", "G003"):
        row = rows[label]
        assert row["status"] == "sampled" and row["cores"] == "2", row
        pts = [tuple(map(float, p.split())) for p in row["core_points"].split("; ")]
        assert len(pts) == 2
        ne = [frame.to_ned(GeoPoint(lat, lon, 488.0))[:2] for lat, lon in pts]
        assert math.dist(ne[0], ne[1]) >= 4.0 - 0.5  # distinct spots (touchdown drift)
        assert (float(row["lat"]), float(row["lon"])) == pytest.approx(pts[0], abs=1e-7)
    ev = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
    assert sum(e["event"] == "landed_to_sample" for e in ev) == 4
    assert rows["G001"]["status"] == "not_found"
