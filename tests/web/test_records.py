"""The flight record read back through the readers beside its writers: a run written by the
real agent flying the simulator, every column of every file, and the mission's own copy that
makes a run folder replay from anywhere."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from uav_soil.mission._mission import load_mission
from uav_soil.records._events import (
    ImageArchive,
    TrackWriter,
    _fmt,
    keep_mission,
    read_events,
    read_poses,
    read_track,
)
from uav_soil.web._replay import load_run

REPO = Path(__file__).resolve().parents[2]


def _as_written(v: object) -> str:
    return str(_fmt(int(v) if isinstance(v, bool) else v))


def _raw(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_real_run_reads_back_column_by_column(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "uav_soil.cli", "fly", "--sim", "--seed", "3",
                        "--speedup", "200", "--out", str(out)], capture_output=True,
                       text=True, timeout=300, cwd=REPO, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stdout + r.stderr
    # track.csv: every row, every column, each read as its writer wrote it
    rows, bad = read_track(out / "track.csv")
    raw = _raw(out / "track.csv")
    assert bad == 0 and len(rows) == len(raw) > 100
    assert list(raw[0]) == list(TrackWriter.FIELDS)
    for got, text in zip(rows, raw, strict=True):
        assert list(got) == list(TrackWriter.FIELDS)
        for k in TrackWriter.FIELDS:
            assert _as_written(got[k]) == text[k], (k, got[k], text[k])
    for k in TrackWriter.FIELDS:  # no column is empty throughout
        assert any(v not in (None, "") and not (isinstance(v, float) and math.isnan(v))
                   for v in (row[k] for row in rows)), k
    # images/poses.csv and the images it names
    poses, bad = read_poses(out / "images")
    raw_poses = _raw(out / "images" / "poses.csv")
    assert bad == 0 and len(poses) == len(raw_poses) > 3
    for text in raw_poses:
        got = poses[int(text["image_index"])]
        assert list(got) == list(ImageArchive.FIELDS)
        assert all(_as_written(got[k]) == text[k] for k in ImageArchive.FIELDS)
        assert (out / "images" / got["file"]).is_file()
    events, bad = read_events(out / "events.jsonl")
    lines = (out / "events.jsonl").read_text().splitlines()
    assert bad == 0 and events == [json.loads(x) for x in lines]
    # the replay: every row a tel message carrying every column; the stored images
    run = load_run(out)
    assert run.skipped_lines == 0 and run.images == "stored"
    tel = [m for m in run.timeline if m["type"] == "tel"]
    assert len(tel) == len(rows)
    for m, row in zip(tel, rows, strict=True):
        assert all(m[k] == row[k] or (m[k] != m[k] and row[k] != row[k])
                   for k in TrackWriter.FIELDS)
    for index, pose in poses.items():
        png = run.image_png(index, "image")
        assert png is not None, index
        shown = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
        stored = cv2.imread(str(out / "images" / pose["file"]), cv2.IMREAD_GRAYSCALE)
        assert np.array_equal(shown, stored)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mission_file"] == "mission/paper-high-visibility.toml"
    assert load_mission(out / summary["mission_file"]).name == "paper-high-visibility"


def test_the_mission_copy_stands_alone(tmp_path: Path) -> None:
    src = tmp_path / "src"
    (src / "fields").mkdir(parents=True)
    shutil.copy(REPO / "missions" / "fields" / "demo-farm.geojson", src / "fields")
    elsewhere = tmp_path / "maps"
    elsewhere.mkdir()
    mask = np.zeros((200, 200), np.uint8)
    mask[90:110, 90:110] = 255
    cv2.imwrite(str(elsewhere / "soil.png"), mask)
    text = (REPO / "missions" / "grid-sampling.toml").read_text().replace(
        "[sim]\n", f"[sim]\nmap = '{elsewhere / 'soil.png'}'\n")
    (src / "farm.toml").write_text(text)
    original = load_mission(src / "farm.toml")
    run = tmp_path / "run"
    kept = keep_mission(original, run)
    assert kept["mission_file"] == "mission/farm.toml" and "mission_copy_error" not in kept
    assert kept["mission_source"] == str(src / "farm.toml")
    shutil.rmtree(src)  # the originals go: the copy is whole
    shutil.rmtree(elsewhere)
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        copy = load_mission(Path("run") / kept["mission_file"])
    finally:
        os.chdir(cwd)
    assert copy.area.polygon_ne == original.area.polygon_ne
    assert copy.area.holes_ne == original.area.holes_ne
    assert (tmp_path / copy.sim.map_png).resolve() == (run / "mission" / "soil.png").resolve()
    assert copy.area.boundary_path.endswith("mission/fields/demo-farm.geojson")
    # a mission that cannot be copied is said so; the flight is not stopped
    gone = keep_mission(original, tmp_path / "run2")
    assert gone["mission_file"] == original.path and "mission_copy_error" in gone


def test_a_boundary_outside_the_missions_folder_is_copied_beside_it(tmp_path: Path) -> None:
    (tmp_path / "fields").mkdir()
    (tmp_path / "missions").mkdir()
    shutil.copy(REPO / "missions" / "fields" / "demo-farm.geojson", tmp_path / "fields")
    (tmp_path / "missions" / "farm.toml").write_text(
        (REPO / "missions" / "grid-sampling.toml").read_text().replace(
            '"fields/demo-farm.geojson"', '"../fields/demo-farm.geojson"'))
    original = load_mission(tmp_path / "missions" / "farm.toml")
    kept = keep_mission(original, tmp_path / "run")
    shutil.rmtree(tmp_path / "fields")
    copy = load_mission(tmp_path / "run" / kept["mission_file"])
    assert (tmp_path / "run" / "mission" / "demo-farm.geojson").is_file()
    assert copy.area.polygon_ne == original.area.polygon_ne
