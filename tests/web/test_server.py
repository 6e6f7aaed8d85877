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

from uav_soil.errors import ConfigError
from uav_soil.flight._flight import Control
from uav_soil.mission._mission import load_mission
from uav_soil.records._events import EventLog, TrackWriter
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
    """A run folder written by the record's own writers (EventLog's format, TrackWriter)."""
    recs = [{"t_rel_s": 0.0, "event": "start", "file": "missions/paper-high-visibility.toml"},
            {"t_rel_s": 1.0, "event": "sim_started", "pid": 1, "ready": {}},
            {"t_rel_s": 2.0, "event": "vehicle_mode", "mode": "offboard", "armed": True}]
    recs += [{"t_rel_s": 2.0 + i, "event": "step", **_step(i, found=i == 3)}
             for i in (1, 2, 3)]
    recs.insert(4, {"t_rel_s": 3.2, "event": "paused", "step": 1, "phase": "searching"})
    recs.insert(5, {"t_rel_s": 3.6, "event": "resumed", "step": 1})
    recs.append({"t_rel_s": 6.0, "event": "end", "status": "found", "exit_code": 0})
    lines = [json.dumps(r) for r in recs]
    lines.insert(3, "{torn line")
    (d / "events.jsonl").write_text("\n".join(lines) + "\n")
    track = TrackWriter(d / "track.csv")
    for k in range(30):  # the track's wall clock starts 1.5 s after the events'
        t = 0.2 * k
        step = sum(1 for i in (1, 2, 3) if 2.0 + i <= t + 1.5)
        track.write(t_vehicle_s=4 * t, time_boot_ms=int(4000 * t), t_wall_s=t, north_m=t,
                    east_m=0.0, down_m=-3.0, height_m=3.0, yaw_deg=0.0, lat_deg=47.0,
                    lon_deg=8.0, alt_amsl_m=500.0, armed=1, mode="offboard", step=step,
                    distance_m=t)
    track.close()
    with (d / "track.csv").open("a") as fh:
        fh.write("bad,row\n")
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
    assert len(tel) == 30  # every row of the track (the old reader dropped them all)
    assert set(TrackWriter.FIELDS) <= set(tel[0])
    first3 = next(m for m in tel if m["step"] == 3)
    step3 = next(m for m in run.timeline if m.get("rec", {}).get("event") == "step"
                 and m["rec"]["step"] == 3)
    assert 0 <= first3["t"] - step3["t"] <= 0.25  # the track is on the events' clock
    assert tel[-1]["armed"] is True
    # a pause, then the phase it interrupted again
    assert [m["phase"] for m in tel if 3.25 < m["t"] < 3.55] and \
        {m["phase"] for m in tel if 3.25 < m["t"] < 3.55} == {"paused"}
    assert {m["phase"] for m in tel if 3.65 < m["t"] < 4.9} == {"searching"}
    end = run.final_state()
    assert end.status == "found" and end.samples[0].lat == 47.1 and len(end.scans) == 3
    assert end.samples[0].label == "S1" and end.exit_code == 0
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


def test_the_page_gets_the_field_polygon_with_its_holes() -> None:
    import dataclasses
    from types import SimpleNamespace

    ring = ((-10.0, -10.0), (20.0, -10.0), (20.0, 30.0), (-10.0, 30.0))
    hole = ((0.0, 0.0), (5.0, 0.0), (5.0, 5.0))
    area = SimpleNamespace(north_min_m=-10.0, north_max_m=20.0, east_min_m=-10.0,
                           east_max_m=30.0, polygon_ne=ring, holes_ne=(hole, hole[:2]))
    info = mission_info(dataclasses.replace(MISSION, area=area))
    assert info["area"]["boundary"] == [list(p) for p in ring]
    assert info["area"]["holes"] == [[list(p) for p in hole]]  # fewer than 3 vertices: none
    box = mission_info(MISSION)["area"]
    assert box["holes"] == [] and len(box["boundary"]) == 4


@pytest.mark.asyncio
async def test_every_error_is_json_the_servers_own_included() -> None:
    events, control = EventLog(None), Control()
    async with WebServer("127.0.0.1:0", ViewState(mission_info(MISSION)), events=events,
                         control=control) as srv, aiohttp.ClientSession() as http:
        checks = [("GET", "api/command", None, 405), ("PUT", "api/state", None, 405),
                  ("POST", "api/command", b"x" * (200 * 1024), 413),
                  ("GET", "no/such/page", None, 404), ("GET", "api/basemap.png", None, 404)]
        for method, path, data, want in checks:
            async with http.request(method, f"{srv.base_url}{path}", data=data) as r:
                assert r.status == want, (method, path)
                assert r.content_type == "application/json", (method, path)
                body = await r.json()
                assert isinstance(body["error"], str) and body["error"], body
        assert not control.abort.is_set() and not control.paused


def _cell_events(events: EventLog) -> None:
    """What fly_sampling emits for three cells: the first sampled, the second not found,
    the third interrupted after its soil was found."""
    events.emit("home", lat_deg=47.0, lon_deg=8.0, alt_m=400.0)
    events.emit("cell_start", id=1, cell="G001", north_m=1.0, east_m=2.0)
    events.emit("step", **_step(1))
    events.emit("step", **_step(2, found=True))
    events.emit("cell_end", id=1, cell="G001", status="sampled", lat=47.00001, lon=8.00002,
                reason="found; landed")
    events.emit("cell_start", id=2, cell="G002", north_m=5.0, east_m=2.0)
    for i in (3, 4, 5):
        events.emit("step", **_step(i))
    events.emit("cell_end", id=2, cell="G002", status="not_found", lat=47.0, lon=8.0,
                reason="truncated")
    events.emit("cell_start", id=3, cell="G003", north_m=9.0, east_m=2.0)
    events.emit("step", **_step(6))


def test_the_state_follows_a_sampling_flight_cell_by_cell() -> None:
    from uav_soil.plan import sampling_plan
    from uav_soil.shipped import resolve_mission
    from uav_soil.web._state import cells_info

    mission = load_mission(resolve_mission("grid-sampling"))
    st = ViewState(mission_info(mission))
    st.cells = cells_info(sampling_plan(mission))
    n = sum(1 for c in st.cells if c["id"] is not None)
    assert n == 11 and all(len(c["rings"][0]) >= 4 for c in st.cells)
    events = EventLog(None)
    events.subscribe(lambda rec: st.apply({"type": "ev", "rec": rec}))
    _cell_events(events)
    api = st.api_state()
    assert api["cell"] == {"id": 3, "label": "G003", "of": 11, "step": 1, "max_steps": 25}
    assert api["sortie"] == 1 and api["step"] == 6
    assert api["cells"] == {"pending": 8, "flying": 1, "sampled": 1, "not_found": 1}
    [sample] = api["samples"]  # labelled with the record's id, placed by the record
    assert sample["id"] == "G001" and sample["cell"] == 1 and sample["lat"] == 47.00001
    events.emit("step", **_step(7, found=True))
    events.emit("end", status="interrupted", exit_code=130, error="")
    api = st.api_state()
    assert api["exit_code"] == 130 and api["cell"] is None and api["phase"] == "ended"
    assert api["cells"] == {"found": 1, "sampled": 1, "not_found": 1, "not_visited": 8}
    assert [s["id"] for s in api["samples"]] == ["G001", "G003"]
    st.apply({"type": "tel", "phase": "ending", "north_m": 1.0, "east_m": 1.0})
    assert st.phase == "ended"  # telemetry after the end keeps the end


@pytest.mark.asyncio
async def test_the_live_page_gets_the_cells_the_agent_flies() -> None:
    from types import SimpleNamespace

    from uav_soil.plan import sampling_plan
    from uav_soil.shipped import resolve_mission

    mission = load_mission(resolve_mission("grid-sampling"))
    plan = sampling_plan(mission)
    events, control = EventLog(None), Control()
    async with WebServer("127.0.0.1:0", ViewState(mission_info(mission)), events=events,
                         control=control) as srv, aiohttp.ClientSession() as http:
        srv.flight = SimpleNamespace(sampling=SimpleNamespace(plan=plan))
        async with http.ws_connect(f"{srv.base_url}ws") as page:
            assert (await _recv(page, "init"))["cells"] == []
            _cell_events(events)
            msg = await _recv(page, "cell_start")
            assert [c["label"] for c in msg["cells"] if c["id"]] == [c.label for c in plan.cells]
            for _ in range(100):
                if srv.state.step == 6:
                    break
                await asyncio.sleep(0.02)
        async with http.ws_connect(f"{srv.base_url}ws") as late:
            init = await _recv(late, "init")
            assert init["cell"]["label"] == "G003" and init["cell_step0"] == 5
            assert [c["status"] for c in init["cells"][:3]] == ["sampled", "not_found",
                                                                "flying"]
        async with http.get(f"{srv.base_url}api/state") as r:
            state = await r.json()
        assert state["cell"]["label"] == "G003" and state["sortie"] == 1
