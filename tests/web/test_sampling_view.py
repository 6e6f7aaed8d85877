"""A sampling job in a real browser (Debian's chromium via Playwright), flown by the real agent
over the simulator with a GeoTIFF basemap the test makes: the cells change colour on the page
as they are sampled, a pause and a resume, the end of the run; then the run folder, moved
elsewhere with its mission file gone, replayed from another folder: the track, the vehicle
at three moments, the phases, a stored image, the cells' final status, the basemap."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Point, Polygon

from tests.web.conftest import REPO, OfflinePage, open_offline, poll, serve
from tests.web.geotiff import MARK_RGB, write_orthophoto
from uav_soil.frames import GeoPoint, LocalFrame
from uav_soil.records._events import read_events, read_track

SIM_HOME = GeoPoint(47.397742, 8.545594, 488.0)
MARK_NE = (120.0, 150.0)
"""Where the basemap's marker is (outside the L-shaped field, inside the map's view)."""
SHOTS = os.environ.get("UAV_SOIL_SHOTS")
"""A folder to copy the screenshots to (docs/web.md's: ``UAV_SOIL_SHOTS=docs/figures``)."""
FILL_ALPHA = {"sampled": 0.34, "not_found": 0.34}
"""How opaque the page fills a finished cell (app.js drawCell)."""


def _s(p: OfflinePage, expr: str) -> Any:
    return p.page.evaluate(f"() => {{ const S = window.uavView.state; return {expr}; }}")


def _state(p: OfflinePage) -> dict[str, Any] | None:
    return p.page.evaluate("""() => { const S = window.uavView && window.uavView.state;
        return S ? {phase: S.phase, step: S.step, status: S.status, exitCode: S.exitCode,
                    tel: S.tel, cells: S.cells.map((c) => [c.label, c.status]),
                    cell: S.cell && S.cell.label, samples: S.samples.map((s) => s.id),
                    track: S.track.length, scans: S.scans.length, home: S.home,
                    image: S.lastImage} : null; }""")


def _layers(p: OfflinePage, **on: bool) -> None:
    for name, checked in on.items():
        p.page.set_checked(f"#layer-{name}", checked)


def _pixel(p: OfflinePage, n: float, e: float) -> list[int]:
    return list(p.page.evaluate(f"() => window.uavView.pixel({n}, {e})"))


def _mark_ne(p: OfflinePage) -> tuple[float, float]:
    """The marker's lat/lon, in the frame of the home the page was told."""
    mark = LocalFrame(SIM_HOME).to_geodetic(*MARK_NE)
    h = _s(p, "S.home")
    n, e, _ = LocalFrame(GeoPoint(h["lat_deg"], h["lon_deg"], h["alt_m"])).to_ned(
        GeoPoint(mark.lat_deg, mark.lon_deg, h["alt_m"]))
    return n, e


def _quiet_point(ring: list[list[float]], sample_ne: tuple[float, float]) -> tuple[float, float]:
    """A point of the cell far from its sample point (the label, the sample's mark) and 5 m
    inside its edges."""
    poly = Polygon([(e, n) for n, e in ring]).buffer(-5.0)
    x0, y0, x1, y1 = poly.bounds
    best = max(((x, y) for x in np.linspace(x0, x1, 25) for y in np.linspace(y0, y1, 25)
                if poly.contains(Point(x, y))),
               key=lambda q: math.hypot(q[0] - sample_ne[1], q[1] - sample_ne[0]))
    return best[1], best[0]


def _hex(colour: str) -> list[int]:
    c = colour.strip().lstrip("#")
    return [int(c[i:i + 2], 16) for i in (0, 2, 4)]


def _api(base: str, path: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
    req = urllib.request.Request(f"{base}{path}", data=json.dumps(body).encode()
                                 if body is not None else None, method="POST" if body else "GET",
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=10) as r:
        return dict(json.loads(r.read()))


def _field(tmp: Path) -> tuple[Path, Path]:
    """A mission folder as a user keeps one: the mission, its field file beside it (a
    relative path) and an orthophoto of the farm."""
    here = tmp / "farm"
    (here / "fields").mkdir(parents=True)
    shutil.copy(REPO / "missions" / "fields" / "demo-farm.geojson", here / "fields")
    shutil.copy(REPO / "missions" / "grid-sampling.toml", here / "farm.toml")
    frame = LocalFrame(SIM_HOME)
    c, mark = frame.to_geodetic(10.0, 0.0), frame.to_geodetic(*MARK_NE)
    write_orthophoto(here / "ortho.tif", center=(c.lat_deg, c.lon_deg), size_m=520.0,
                     mark=(mark.lat_deg, mark.lon_deg), rng=np.random.default_rng(11))
    return here, here / "ortho.tif"


def test_a_sampling_job_live_then_replayed_from_another_folder(browser: Any,
                                                               tmp_path: Path) -> None:
    here, _ = _field(tmp_path)
    fly = serve(["fly", "--sim", "--mission", "farm.toml", "--seed", "1", "--speedup", "25",
                 "--web", "0",
                 "--basemap", "ortho.tif", "--out", "run"], here / "run", cwd=here)
    try:
        p = open_offline(browser, fly.url)
        poll(lambda: (_state(p) or {}).get("home") and _s(p, "S.cells.length") > 0, 90,
             "the home and the cells")
        _layers(p, soil=False, scans=False, track=False)
        cells = _s(p, "S.cells.map((c) => ({label: c.label, id: c.id, rings: c.rings, "
                      "n: c.north_m, e: c.east_m}))")
        g5 = next(c for c in cells if c["id"] == 5)
        spot = _quiet_point(g5["rings"][0], (g5["n"], g5["e"]))
        # the basemap under the field: its marker's colour where its lat/lon is
        mark = _mark_ne(p)
        poll(lambda: _pixel(p, *mark)[:3] == list(MARK_RGB), 20, "the basemap's marker")
        assert _pixel(p, mark[0], mark[1] + 12.0)[:3] != list(MARK_RGB)
        assert p.page.is_visible("#layer-basemap")
        assert _s(p, "S.cells[4].status") == "pending"
        before = _pixel(p, *spot)  # the basemap through a pending cell (outlined only)
        # live cell progress; /api/state says the same
        poll(lambda: _s(p, "S.cell && S.cell.id"), 60, "a cell under way")
        text = p.page.text_content("#st-cell") or ""
        label, n = _s(p, "S.cell.label"), _s(p, "S.cell.id")
        assert text.startswith(f"{label} · cell {n} of 11 · step ") and text.endswith(
            " / 25 · sortie 1"), text
        api = _api(fly.base, "/api/state")
        assert api["cell"]["of"] == 11 and api["sortie"] == 1 and api["cell"]["id"] >= n
        # pause, then resume: the phase comes back
        poll(lambda: (_s(p, "S.cell && S.cell.id") or 0) >= 3, 120, "cell 3 under way")
        p.page.click("#btn-pause")
        poll(lambda: _s(p, "S.phase") == "paused", 30, "paused")
        paused_step = _s(p, "S.step")
        p.page.wait_for_timeout(800)
        assert _s(p, "S.step") == paused_step
        poll(lambda: not p.page.is_disabled("#btn-resume"), 10, "resume enabled")
        p.page.click("#btn-resume")
        poll(lambda: _s(p, "S.phase").startswith(("cell G", "to G")), 30,
             "the phase after resuming")
        # cell 5 done: it takes its status's colour over the basemap
        poll(lambda: _s(p, "S.cells[4].status") in FILL_ALPHA, 180, "cell 5 done")
        status = _s(p, "S.cells[4].status")
        colour = _hex(_s(p, "getComputedStyle(document.documentElement)"
                            f".getPropertyValue('--cell-{status}')"))
        k = FILL_ALPHA[status]
        want = [round(b * (1 - k) + c * k) for b, c in zip(before[:3], colour, strict=True)]
        poll(lambda: all(abs(a - b) <= 3 for a, b in zip(_pixel(p, *spot)[:3], want,
                                                           strict=True)), 10,
             f"the {status} colour {want} at {spot} (was {before})")
        _layers(p, scans=True, track=True)
        p.page.screenshot(path=str(tmp_path / "web-sampling-live.png"))
        _layers(p, soil=True)
        # wait in the page's own calls: its requests pass through this process's route
        # handler (open_offline), which a blocking wait would hold back
        poll(lambda: p.page.wait_for_timeout(100) or fly.proc.poll() is not None, 400,
             "the agent's exit", period=0.01)
        code = fly.wait(10)
        summary = json.loads((here / "run" / "summary.json").read_text())
        # the end: status and exit code, nobody commanding, the last telemetry kept
        end = poll(lambda: (lambda s: s if s and s["status"] else None)(_state(p)), 30,
                   "the end on the page")
        assert end["status"] == summary["status"] and end["exitCode"] == code
        poll(lambda: "agent exited" in (p.page.text_content("#chip-conn") or ""), 30,
             "the agent's exit")
        result = p.page.text_content("#result") or ""
        assert f"exit {code}" in result and "no longer commands the vehicle" in result
        assert "no longer commands" in (p.page.text_content("#control-note") or "")
        assert all(p.page.is_disabled(f"#btn-{b}") for b in ("pause", "resume", "abort"))
        assert end["phase"] == "ended" and isinstance(end["tel"].get("north_m"), float)
        with (here / "run" / "cells.geojson").open() as fh:
            recorded = {f["properties"]["cell"]: f["properties"]["status"]
                        for f in json.load(fh)["features"]}
        assert dict(end["cells"]) == recorded
        with (here / "run" / "samples.csv").open() as fh:
            ids = [r["cell"] for r in csv.DictReader(fh) if r["status"] in ("sampled", "found")]
        assert end["samples"] == ids and len(ids) >= 2
        # the last capture's image: the view stayed up for the page to fetch it
        poll(lambda: p.page.evaluate(
            "() => [...document.querySelectorAll('.camera img')].every((i) =>"
            " i.complete && i.naturalWidth > 0) && Number(document.getElementById("
            "'cam-image').dataset.index) === window.uavView.state.lastImage"), 10,
             "the last camera image and its mask")
        p.page.screenshot(path=str(tmp_path / "web-sampling-live-end.png"))
        assert p.refused == [] and p.errors == []
    finally:
        fly.stop()
    _replay_elsewhere(browser, tmp_path, here, recorded, ids)


def _replay_elsewhere(browser: Any, tmp_path: Path, here: Path, cells: dict[str, str],
                      ids: list[str]) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.move(str(here / "run"), elsewhere / "moved")
    shutil.move(str(here / "ortho.tif"), elsewhere / "ortho.tif")
    shutil.rmtree(here)  # the mission file and its field are gone: the run's copy remains
    run = elsewhere / "moved"
    rows, _ = read_track(run / "track.csv")
    events, _ = read_events(run / "events.jsonl")
    view = serve(["view", "moved", "--web", "0", "--basemap", "ortho.tif"], run,
                 cwd=elsewhere)
    try:
        assert "unreadable" not in "".join(view.stderr)
        p = open_offline(browser, view.url)
        poll(lambda: p.page.evaluate("() => window.uavView.replay.duration > 0"), 30,
             "the replay timeline")
        p.page.evaluate("() => window.uavView.setSpeed(0)")
        p.page.click("#rp-play")  # pause the clock: the test moves it
        dur = p.page.evaluate("() => window.uavView.replay.duration")

        def at(t: float) -> dict[str, Any]:
            p.page.evaluate(f"() => window.uavView.seek({t})")
            s = _state(p)
            assert s is not None
            return s

        at(0.0)  # before the first capture: empty camera frames, no broken-image text
        assert p.page.evaluate("() => document.getElementById('cam-image')"
                               ".getAttribute('src')") is None
        assert p.page.text_content("#cam-note") == "no image yet"
        # the vehicle at three moments is where the track says it was then
        by_ms = {r["time_boot_ms"]: r for r in rows}
        seen = []
        for frac in (0.25, 0.5, 0.75):
            s = at(frac * dur)
            row = by_ms[s["tel"]["time_boot_ms"]]
            assert s["tel"]["north_m"] == row["north_m"] and s["tel"]["east_m"] == row["east_m"]
            # the panel is drawn on the next animation frame after the seek
            want = f"{row['north_m']:.2f} / {row['east_m']:.2f} m"
            poll(lambda want=want: p.page.text_content("#st-ne") == want, 10,
                 f"the status panel showing {want}")
            seen.append((row["time_boot_ms"], row["north_m"], row["east_m"]))
        assert seen[0][0] < seen[1][0] < seen[2][0]
        assert len({(n, e) for _, n, e in seen}) == 3
        # scrubbing back gives what playing to that point gave
        forward = at(0.5 * dur)
        at(dur)
        assert at(0.5 * dur) == forward
        # the phase through the pause and after the resume
        t0 = events[0]["t_rel_s"]
        [paused] = [e for e in events if e["event"] == "paused"]
        [resumed] = [e for e in events if e["event"] == "resumed"]
        assert at((paused["t_rel_s"] + resumed["t_rel_s"]) / 2 - t0)["phase"] == "paused"
        after = next(e["t_rel_s"] for e in events if e["t_rel_s"] > resumed["t_rel_s"] and
                     e["event"] == "step")
        assert at((resumed["t_rel_s"] + after) / 2 - t0)["phase"] == paused["phase"]
        # a stored image loads, by its real name
        s = at(0.5 * dur)
        poll(lambda: p.page.evaluate(
            "() => { const i = document.getElementById('cam-image');"
            " return i.complete && i.naturalWidth > 0; }"), 20, "the stored camera image")
        assert "not stored" not in (p.page.text_content("#cam-note") or "")
        # the end: the whole track, every cell's final status, the samples by their ids
        end = at(dur)
        kept = 0
        last: tuple[float, float] | None = None
        for r in rows:  # the page keeps a point when it moved 5 cm
            if last is None or math.hypot(r["north_m"] - last[0], r["east_m"] - last[1]) > 0.05:
                kept, last = kept + 1, (r["north_m"], r["east_m"])
        assert end["track"] == kept > 100
        assert dict(end["cells"]) == cells and end["samples"] == ids
        # the basemap in the replay, placed from the run's own home
        _layers(p, soil=False)
        mark = _mark_ne(p)
        poll(lambda: _pixel(p, *mark)[:3] == list(MARK_RGB), 20, "the marker in the replay")
        at(0.62 * dur)
        p.page.wait_for_timeout(300)
        p.page.screenshot(path=str(tmp_path / "web-sampling-replay.png"))
        assert p.refused == [] and p.errors == []
    finally:
        view.stop()
    assert view.proc.returncode == 0
    if SHOTS:
        for name in ("web-sampling-live.png", "web-sampling-live-end.png",
                     "web-sampling-replay.png"):
            shutil.copy(tmp_path / name, Path(SHOTS) / name)
