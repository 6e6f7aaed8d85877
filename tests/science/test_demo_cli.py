"""``uav-soil demo`` and the command's error handling, through the real entry point."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from uav_soil.cli import main


def test_demo_draws_an_episode(tmp_path: Path, capsys) -> None:
    code = main(["demo", "--seed", "3", "--out", str(tmp_path)])
    out = json.loads(capsys.readouterr().out)
    assert code == (0 if out["status"] == "found" else 1)
    png = cv2.imread(str(tmp_path / "demo.png"))
    assert png is not None and png.shape[0] > 400
    assert json.loads((tmp_path / "demo.json").read_text())["steps"] == out["steps"]


def test_demo_on_a_png_map(tmp_path: Path, capsys) -> None:
    mask = np.zeros((400, 400), np.uint8)
    mask[150:260, 230:340] = 255
    cv2.imwrite(str(tmp_path / "m.png"), mask)
    code = main(["demo", "--map", str(tmp_path / "m.png"), "--out", str(tmp_path / "o")])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["status"] == "found"


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "uav_soil.cli", *args], capture_output=True,
                          text=True, timeout=60)


def test_bad_arguments_exit_2_with_one_clear_line(tmp_path: Path) -> None:
    junk = tmp_path / "junk.png"
    junk.write_text("nope")
    cases = [
        (["demo", "--theta", "0"], "theta"),
        (["demo", "--method", "zigzag"], "unknown method"),
        (["demo", "--map", str(junk)], "not a readable image"),
        (["demo", "--abundance", "2"], "abundance"),
    ]
    for argv, needle in cases:
        r = _run(*argv, "--out", str(tmp_path / "o"))
        assert r.returncode == 2, (argv, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and needle in lines[0], r.stderr
        assert "Traceback" not in r.stderr
