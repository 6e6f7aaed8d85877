"""The mission view in a real browser (Debian's chromium via Playwright), against the real
agent flying the real simulator, offline except loopback."""

from __future__ import annotations

import json
import math
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tests.web.conftest import REPO, OfflinePage, open_offline, poll, serve

MISSIONS = REPO / "missions"


def _state(p: OfflinePage) -> dict[str, Any]:
    return p.page.evaluate("""() => { const s = window.uavView && window.uavView.state;
        return s ? {phase: s.phase, step: s.step, status: s.status, tel: s.tel,
                    scans: s.scans.length, samples: s.samples, control: s.control,
                    image: s.lastImage, mission: !!s.mission} : null; }""")


def _post(base: str, body: dict[str, Any]) -> tuple[int, dict[str, Any]]:
    req = urllib.request.Request(f"{base}/api/command", data=json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json"}, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_live_flight_watched_paused_and_aborted_from_the_page(browser: Any,
                                                             tmp_path: Path) -> None:
    out = tmp_path / "run"
    # a field of soil specks, none big enough to be found: the flight searches until aborted
    rng = np.random.default_rng(7)
    field = np.zeros((1000, 1000), np.uint8)
    for x, y in rng.integers(20, 980, (400, 2)):
        cv2.circle(field, (int(x), int(y)), 6, 255, -1)
    cv2.imwrite(str(tmp_path / "specks.png"), field)
    mission = tmp_path / "specks.toml"
    mission.write_text((MISSIONS / "paper-high-visibility.toml").read_text().replace(
        "[sim]\n", f"[sim]\nmap = \"{tmp_path / 'specks.png'}\"\n"))
    fly = serve(["fly", "--sim", "--mission", str(mission), "--speedup", "4", "--web", "0",
                 "--out", str(out)], out)
    try:
        assert fly.url.startswith("http://127.0.0.1:") and fly.token
        viewer = open_offline(browser, fly.base + "/")  # no token: read-only
        pilot = open_offline(browser, fly.url)
        poll(lambda: (_state(pilot) or {}).get("mission"), 30, "the init message")
        s0 = poll(lambda: (lambda s: s if s and s["step"] >= 1 and
                           isinstance(s["tel"].get("north_m"), float) else None)(
            _state(pilot)), 90, "the first step with telemetry")
        img0 = poll(lambda: pilot.page.evaluate(
            "() => { const i = document.getElementById('cam-image');"
            " const m = document.getElementById('cam-mask');"
            " return i.complete && i.naturalWidth > 0 && m.complete && m.naturalWidth > 0"
            " ? Number(i.dataset.index) : null; }"), 30, "a camera image and its mask")
        # the vehicle marker (its telemetry) and the status move while the simulator flies
        def moved_on() -> dict[str, Any] | None:
            s = _state(pilot)
            t = s["tel"]
            far = math.hypot(t["north_m"] - s0["tel"]["north_m"],
                             t["east_m"] - s0["tel"]["east_m"]) > 1.0
            return s if far and s["step"] >= s0["step"] + 2 else None
        s1 = poll(moved_on, 90, "the vehicle to move 1 m and two more steps")
        marker = pilot.page.text_content("#st-ne")
        assert marker != "– / – m"
        poll(lambda: pilot.page.evaluate(  # the status panel shows the state's step
            "() => document.getElementById('st-step').textContent"
            " === `${window.uavView.state.step} / 300`"), 10, "the step in the status panel")
        assert s1["phase"] == "searching"
        poll(lambda: pilot.page.evaluate(
            f"() => {{ const i = document.getElementById('cam-image');"
            f" return i.complete && i.naturalWidth > 0 && Number(i.dataset.index) > {img0}; }}"),
            60, "a newer camera image")
        # telemetry at >= 5 Hz: count tel messages over 2 s
        n0 = pilot.page.evaluate("() => window.uavView.latencies.length")
        pilot.page.wait_for_timeout(2000)
        n1 = pilot.page.evaluate("() => window.uavView.latencies.length")
        assert n1 - n0 >= 8, (n0, n1)
        # "N ms behind" is measured on the agent's clock (Date.now against t_wall): never
        # ahead of it (performance.timeOrigin + now() ran ~40 ms behind the wall clock here)
        lat = pilot.page.evaluate(f"() => window.uavView.latencies.slice({n0}, {n1})")
        assert min(lat) > -2.0, lat

        # without the token: no controls, and the API refuses
        assert _state(viewer)["control"] is False
        assert viewer.page.is_disabled("#btn-abort") and viewer.page.is_disabled("#btn-pause")
        res = viewer.page.evaluate("""async () => { const r = await fetch('/api/command',
            {method: 'POST', headers: {'Content-Type': 'application/json'},
             body: JSON.stringify({command: 'abort'})}); return [r.status, await r.json()]; }""")
        assert res[0] == 403 and "token" in res[1]["error"]
        assert _post(fly.base, {"command": "abort", "token": "wrong"})[0] == 403
        assert _post(fly.base, {"command": "land", "token": fly.token})[0] == 400
        assert fly.proc.poll() is None  # none of that touched the flight

        # pause and resume from the page
        assert _state(pilot)["control"] is True
        pilot.page.click("#btn-pause")
        poll(lambda: _state(pilot)["phase"] == "paused", 30, "the paused phase")
        pilot.page.screenshot(path=str(out / "web-live.png"))
        paused_step = _state(pilot)["step"]
        pilot.page.wait_for_timeout(1500)
        assert _state(pilot)["step"] == paused_step
        poll(lambda: not pilot.page.is_disabled("#btn-resume"), 10, "resume enabled")
        pilot.page.click("#btn-resume")
        poll(lambda: _state(pilot)["step"] > paused_step, 60, "a step after resuming")

        # abort: two clicks (arm, confirm); the flight ends, exit 1, "aborted"
        pilot.page.click("#btn-abort")
        assert "Confirm" in pilot.page.text_content("#btn-abort")
        pilot.page.click("#btn-abort")
        code = fly.wait(90)
        stdout = fly.proc.stdout.read() if fly.proc.stdout else ""
        assert code == 1, stdout
        assert "status       aborted (exit 1)" in stdout
        poll(lambda: _state(viewer)["status"] == "aborted", 15, "the viewer sees the end")
        viewer.page.screenshot(path=str(out / "web-live-ended.png"))
        events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
        cmds = [e["command"] for e in events if e["event"] == "web_command"]
        assert cmds == ["pause", "resume", "abort"]
        assert pilot.refused == [] and viewer.refused == []
        assert pilot.errors == [] and viewer.errors == []
    finally:
        fly.stop()


def test_replay_reaches_the_found_point(browser: Any, tmp_path: Path) -> None:
    out = tmp_path / "run"
    fly = serve(["fly", "--sim", "--seed", "3", "--speedup", "25", "--web", "0",
                 "--out", str(out)], out)
    try:
        assert fly.wait(120) == 0
    finally:
        fly.stop()
    summary = json.loads((out / "summary.json").read_text())
    found = summary["found"]
    view = serve(["view", str(out), "--web", "0"], out)
    try:
        assert "token" not in view.url  # a replay has nothing to command
        p = open_offline(browser, view.url)
        poll(lambda: p.page.evaluate("() => window.uavView.replay.duration > 0"), 30,
             "the replay timeline")
        assert p.page.is_visible("#replaybar")
        # scrub to the middle: part of the scans, nothing found yet
        p.page.evaluate("() => { window.uavView.setSpeed(0); window.uavView.seek(0); }")
        p.page.click("#rp-play")  # pause
        dur = p.page.evaluate("() => window.uavView.replay.duration")
        p.page.evaluate(f"() => window.uavView.seek({dur / 2})")
        mid = _state(p)
        assert 0 < mid["scans"] < summary["steps"] and mid["samples"] == []
        # play fast to the end: the found sample where the agent reported it
        p.page.evaluate("() => window.uavView.setSpeed(100)")
        p.page.click("#rp-play")
        end = poll(lambda: (lambda s: s if s and s["status"] == "found" else None)(_state(p)),
                   60, "the replay's end")
        assert end["scans"] == summary["steps"]
        # the vehicle and its track are shown (the replay once dropped every track row)
        assert isinstance(end["tel"].get("north_m"), float)
        assert p.page.evaluate("() => window.uavView.state.track.length") > 20
        assert p.page.text_content("#st-ne") != "– / – m"
        [sample] = end["samples"]
        assert math.isclose(sample["north_m"], found["north_m"], abs_tol=1e-6)
        assert math.isclose(sample["east_m"], found["east_m"], abs_tol=1e-6)
        assert "found soil" in p.page.text_content("#result")
        poll(lambda: p.page.evaluate(
            "() => { const i = document.getElementById('cam-image');"
            " return i.complete && i.naturalWidth > 0; }"), 20, "the re-rendered camera view")
        p.page.screenshot(path=str(out / "web-replay.png"))
        assert p.refused == [] and p.errors == []
    finally:
        view.stop()
    assert view.proc.returncode == 0
