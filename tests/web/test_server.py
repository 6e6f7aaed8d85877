"""The mission view's server without a browser: addresses, the command API and its refusals,
the WebSocket stream, drop-oldest queues, the replay loader and the page's assets."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import aiohttp
import pytest

from uav_soil.agent._agent import Control
from uav_soil.agent._events import EventLog
from uav_soil.agent._mission import load_mission
from uav_soil.errors import ConfigError
from uav_soil.web import ViewState, WebServer, mission_info, parse_web_address
from uav_soil.web._replay import load_run
from uav_soil.web._server import _Page

REPO = Path(__file__).resolve().parents[2]
MISSION = load_mission(REPO / "missions" / "paper-high-visibility.toml")


@pytest.mark.parametrize(("text", "want"), [
    ("0", ("127.0.0.1", 0)), ("8080", ("127.0.0.1", 8080)), ("0.0.0.0:0", ("0.0.0.0", 0)),
    (":9000", ("127.0.0.1", 9000)), ("[::1]:0", ("::1", 0)), ("localhost:81", ("localhost", 81)),
])
def test_web_addresses(text: str, want: tuple[str, int]) -> None:
    assert parse_web_address(text) == want


@pytest.mark.parametrize("text", ["", "x", "host:", "1.2.3.4:70000", "-1", "80:80:x"])
def test_bad_web_addresses(text: str) -> None:
    with pytest.raises(ConfigError, match="--web"):
        parse_web_address(text)


def test_fly_refuses_a_bad_web_address_before_flying() -> None:
    r = subprocess.run([sys.executable, "-m", "uav_soil.cli", "fly", "--sim", "--web", "nope"],
                       capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2
    assert "--web 'nope'" in r.stderr and "Traceback" not in r.stderr


def _step(i: int, *, found: bool = False) -> dict[str, Any]:
    return {"step": i, "found": found, "soil_fraction": 0.1 * i, "level": 3,
            "reason": "explore",
            "capture": {"north_m": float(i), "east_m": -float(i), "height_m": 3.0,
                        "yaw_deg": 0.0, "index": i - 1}}


async def _recv(ws: Any, kind: str, n: int = 200) -> dict[str, Any]:
    for _ in range(n):
        msg = json.loads((await ws.receive(timeout=10)).data)
        if msg["type"] == kind or msg.get("rec", {}).get("event") == kind:
            return msg
    raise AssertionError(f"no {kind} message in {n}")


@pytest.mark.asyncio
async def test_commands_need_the_token_and_bad_input_is_a_clear_4xx() -> None:
    events, control = EventLog(None), Control()
    seen: list[dict[str, Any]] = []
    events.subscribe(seen.append)
    async with WebServer("127.0.0.1:0", ViewState(mission_info(MISSION)), events=events,
                         control=control) as srv, aiohttp.ClientSession() as http:
        assert srv.port > 0 and srv.url.endswith(f"?token={srv.token}")
        api = f"{srv.base_url}api/command"

        async def post(data: Any, raw: bool = False) -> tuple[int, dict[str, Any]]:
            kw = {"data": data} if raw else {"json": data}
            async with http.post(api, **kw) as r:
                return r.status, await r.json()

        assert (await post(b"{not json", raw=True))[0] == 400
        assert (await post(["abort"]))[0] == 400
        status, body = await post({"command": "abort"})
        assert status == 403 and "token" in body["error"]
        assert (await post({"command": "abort", "token": "guess"}))[0] == 403
        assert (await post({"command": "abort", "token": 12}))[0] == 403
        status, body = await post({"command": "takeoff", "token": srv.token})
        assert status == 400 and "unknown command" in body["error"]
        assert not control.abort.is_set() and not control.paused
        assert (await post({"command": "pause", "token": srv.token}))[0] == 200
        assert control.paused
        assert (await post({"command": "resume", "token": srv.token}))[0] == 200
        assert not control.paused
        assert (await post({"command": "abort", "token": srv.token}))[0] == 200
        assert control.abort.is_set()
        assert [e["command"] for e in seen if e["event"] == "web_command"] == [
            "pause", "resume", "abort"]
        async with http.get(f"{srv.base_url}api/image/x.png") as r:
            assert r.status in (400, 404)
        async with http.get(f"{srv.base_url}api/image/3.png") as r:
            assert r.status == 404
        async with http.get(f"{srv.base_url}api/soilmap.png") as r:
            assert r.status == 404
        async with http.get(f"{srv.base_url}static/../_server.py") as r:
            assert r.status == 404
        async with http.get(f"{srv.base_url}api/state", headers={"Host": "evil.example"}) as r:
            assert r.status == 421  # a rebound DNS name reads nothing
        async with http.get(f"{srv.base_url}api/state",
                            headers={"Host": f"localhost:{srv.port}"}) as r:
            assert r.status == 200
        events.emit("end", status="aborted", exit_code=1, error="")
        for _ in range(100):
            if srv.state.status:
                break
            await asyncio.sleep(0.02)
        status, body = await post({"command": "resume", "token": srv.token})
        assert status == 409 and "ended" in body["error"]


@pytest.mark.asyncio
async def test_pages_get_a_snapshot_then_every_event_once() -> None:
    events, control = EventLog(None), Control()
    async with WebServer("127.0.0.1:0", ViewState(mission_info(MISSION)), events=events,
                         control=control) as srv, aiohttp.ClientSession() as http:
        async with http.ws_connect(f"{srv.base_url}ws") as viewer:
            init = await _recv(viewer, "init")
            assert init["control"] is False and init["mission"]["max_steps"] == 300
            assert init["mission"]["area"]["boundary"][0] == [-50.0, -50.0]
            events.emit("step", **_step(1))
            got = await _recv(viewer, "step")
            assert got["rec"]["capture"]["north_m"] == 1.0
            events.emit("step", **_step(2))
            async with http.ws_connect(f"{srv.base_url}ws?token={srv.token}") as pilot:
                late = await _recv(pilot, "init")
                assert late["control"] is True
                events.emit("step", **_step(3, found=True))
                # the snapshot has steps 1 and 2; the stream goes on with 3, none twice
                assert [s[5] for s in late["scans"]] == [1, 2]
                assert (await _recv(pilot, "step"))["rec"]["step"] == 3
                assert (await _recv(viewer, "step"))["rec"]["step"] == 2
        async with http.get(f"{srv.base_url}api/state") as r:
            state = await r.json()
        assert state["step"] == 3 and state["samples"][0]["north_m"] == 3.0
        for key in ("phase", "step", "mode", "armed", "north_m", "east_m", "height_m",
                    "yaw_deg", "lat", "lon", "soil_fraction", "samples"):
            assert key in state


def test_a_slow_page_drops_the_oldest_counts_it_and_resyncs() -> None:
    page = _Page(None, 3, False)  # type: ignore[arg-type]
    for i in range(5):
        page.put(str(i))
    assert list(page.queue) == ["2", "3", "4"] and page.dropped == 2 and page.resync


def _write_run(d: Path) -> None:
    recs = [{"t_rel_s": 0.0, "event": "start", "file": "missions/paper-high-visibility.toml"},
            {"t_rel_s": 1.0, "event": "sim_started", "pid": 1, "ready": {}},
            {"t_rel_s": 2.0, "event": "vehicle_mode", "mode": "offboard", "armed": True}]
    recs += [{"t_rel_s": 2.0 + i, "event": "step", **_step(i, found=i == 3)}
             for i in (1, 2, 3)]
    recs.append({"t_rel_s": 6.0, "event": "end", "status": "found", "exit_code": 0})
    lines = [json.dumps(r) for r in recs]
    lines.insert(3, "{torn line")
    (d / "events.jsonl").write_text("\n".join(lines) + "\n")
    rows = ["t_rel_s,north_m,east_m,down_m,height_m,yaw_deg,lat_deg,lon_deg,alt_amsl_m,mode,"
            "step"]
    for k in range(30):  # the track's clock starts 1.5 s after the events'
        t = 0.2 * k
        step = sum(1 for i in (1, 2, 3) if 2.0 + i <= t + 1.5)
        rows.append(f"{t:.1f},{t:.2f},0,-3,3,0,47.0,8.0,500,offboard,{step}")
    rows.append("bad,row")
    (d / "track.csv").write_text("\n".join(rows) + "\n")
    (d / "summary.json").write_text(json.dumps({
        "status": "found", "steps": 3, "mission_file": "missions/paper-high-visibility.toml",
        "found": {"north_m": 3.0, "east_m": -3.0, "lat_deg": 47.1, "lon_deg": 8.1}}))


def test_replay_of_a_run_folder(tmp_path: Path) -> None:
    _write_run(tmp_path)
    run = load_run(tmp_path)
    assert run.skipped_lines == 2 and run.mission is not None and run.world is None
    ts = [m["t"] for m in run.timeline]
    assert ts == sorted(ts) and run.duration_s == ts[-1]
    tel = [m for m in run.timeline if m["type"] == "tel"]
    first3 = next(m for m in tel if m["step"] == 3)
    step3 = next(m for m in run.timeline if m.get("rec", {}).get("event") == "step"
                 and m["rec"]["step"] == 3)
    assert 0 <= first3["t"] - step3["t"] <= 0.25  # the track is on the events' clock
    assert tel[-1]["armed"] is True
    end = run.final_state()
    assert end.status == "found" and end.samples[0].lat == 47.1 and len(end.scans) == 3
    assert run.image_png(0, "image") is None  # no images stored, no world to render from


def test_replay_refuses_what_is_not_a_run_folder(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not a run folder"):
        load_run(tmp_path)
    (tmp_path / "events.jsonl").write_text("garbage\n")
    with pytest.raises(ConfigError, match="no readable events"):
        load_run(tmp_path)
    r = subprocess.run([sys.executable, "-m", "uav_soil.cli", "view", str(tmp_path)],
                       capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_the_page_is_small_and_fetches_nothing_from_outside() -> None:
    static = resources.files("uav_soil.web") / "static"
    names = sorted(p.name for p in static.iterdir())
    assert names == ["app.css", "app.js", "index.html"]
    size = sum(len((static / n).read_bytes()) for n in ("app.js", "app.css"))
    assert size <= 300_000
    for n in names:
        text = (static / n).read_text()
        assert "http://" not in text and "https://" not in text and "//cdn" not in text, n


def test_the_page_gets_the_field_polygon_with_its_holes_and_cells() -> None:
    import dataclasses
    from types import SimpleNamespace

    ring = ((-10.0, -10.0), (20.0, -10.0), (20.0, 30.0), (-10.0, 30.0))
    hole = ((0.0, 0.0), (5.0, 0.0), (5.0, 5.0))
    area = SimpleNamespace(north_min_m=-10.0, north_max_m=20.0, east_min_m=-10.0,
                           east_max_m=30.0, polygon_ne=ring, holes_ne=(hole,),
                           cells_ne=(ring[:3], ((1.0, 1.0), (2.0, 2.0))))  # a degenerate cell
    info = mission_info(dataclasses.replace(MISSION, area=area))
    assert info["area"]["boundary"] == [list(p) for p in ring]
    assert info["area"]["holes"] == [[list(p) for p in hole]]
    assert len(info["area"]["cells"]) == 1  # fewer than 3 vertices: nothing to draw
    box = mission_info(MISSION)["area"]
    assert box["holes"] == [] and len(box["boundary"]) == 4
