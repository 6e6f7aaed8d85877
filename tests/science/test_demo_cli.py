"""``uav-soil demo`` and the command's error handling, through the real entry point."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from uav_soil.cli import main


def _has_colour(png: np.ndarray, hex_rgb: str, min_share: float = 0.01) -> bool:
    r, g, b = (int(hex_rgb[i:i + 2], 16) for i in (1, 3, 5))
    close = np.abs(png.astype(int) - np.array([b, g, r])).sum(axis=2) <= 12
    return bool(close.mean() >= min_share)


def test_demo_draws_an_episode_and_reports_it_readably(tmp_path: Path, capsys) -> None:
    from uav_soil._style import NOT_SOIL, SOIL

    code = main(["demo", "--seed", "3", "--out", str(tmp_path)])
    report = capsys.readouterr().out
    saved = json.loads((tmp_path / "demo.json").read_text())
    assert code == (0 if saved["status"] == "found" else 1)
    lines = report.splitlines()
    assert lines[0] == f"status       {saved['status']} (exit {code})"
    assert any(ln.startswith(f"steps        {saved['steps']}, distance") for ln in lines)
    assert f"picture      {tmp_path / 'demo.png'}" in lines and "{" not in report
    png = cv2.imread(str(tmp_path / "demo.png"))
    assert png is not None and png.shape[0] > 400
    # the soil colours of trajectory.png, not grey on white
    assert _has_colour(png, SOIL) and _has_colour(png, NOT_SOIL)


def test_demo_on_a_png_map(tmp_path: Path, capsys) -> None:
    mask = np.zeros((400, 400), np.uint8)
    mask[150:260, 230:340] = 255
    cv2.imwrite(str(tmp_path / "m.png"), mask)
    code = main(["demo", "--map", str(tmp_path / "m.png"), "--out", str(tmp_path / "o"),
                 "--json"])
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
