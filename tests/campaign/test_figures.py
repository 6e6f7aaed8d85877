"""The campaign figures: every method gets its own marker and line style, new methods appear
by themselves, and each figure is written."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import cv2

from uav_soil._style import method_styles
from uav_soil.campaign import CampaignConfig, run_campaign
from uav_soil.campaign.figure_drawer import write_figures
from uav_soil.campaign.figures import FIGURES


def test_method_styles_are_distinct() -> None:
    names = [f"m{i}" for i in range(8)]
    styles = method_styles(names)
    for attr in ("colour", "marker", "line"):
        assert len({repr(getattr(s, attr)) for s in styles.values()}) == 8, attr


def test_figures_follow_the_methods_run(tmp_path: Path) -> None:
    cfg = CampaignConfig(trials=12, seed=5, methods=("lissajous", "heuristic+lawnmower"),
                         thetas=(0.7, 0.2), max_steps=60)
    rows = run_campaign(cfg, workers=1)
    paths = write_figures(tmp_path, rows, cfg)
    assert sorted(p.name for p in paths) == sorted(FIGURES.values())
    for p in paths:
        png = cv2.imread(str(p))
        assert png is not None and png.shape[0] > 300 and png.shape[1] > 500, p


def test_figures_drawn_in_processes_are_the_serial_ones(tmp_path: Path) -> None:
    """The command's way: a FigureDrawer started before the campaign draws every figure in
    processes forked from it, byte for byte the figures drawn here, and the command itself
    never imports matplotlib."""
    cfg = CampaignConfig(trials=12, seed=5, methods=("lissajous", "heuristic+lawnmower"),
                         thetas=(0.7, 0.2), max_steps=60)
    serial = tmp_path / "serial"
    serial.mkdir()
    write_figures(serial, run_campaign(cfg, workers=1), cfg)
    forked = tmp_path / "forked"
    forked.mkdir()
    code = (
        "import sys\n"
        "from uav_soil.campaign.runner import allow_fork\n"
        "allow_fork()\n"
        "from uav_soil.campaign import CampaignConfig, run_campaign\n"
        "from uav_soil.campaign.figure_drawer import FigureDrawer\n"
        f"cfg = CampaignConfig.from_json({cfg.to_json()!r})\n"
        "from pathlib import Path\n"
        f"with FigureDrawer(Path({str(forked)!r}), cfg, processes=2) as d:\n"
        "    paths = d.write(run_campaign(cfg, workers=2))\n"
        "print(len(paths), 'matplotlib' in sys.modules)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(len(FIGURES)), "False"]
    assert sorted(p.name for p in forked.iterdir()) == sorted(FIGURES.values())
    for name in FIGURES.values():
        assert (forked / name).read_bytes() == (serial / name).read_bytes(), name


def test_a_drawer_left_early_stops_at_once(tmp_path: Path) -> None:
    """Leaving it before the rows (an error, Ctrl-C) ends the drawing process while it is
    still importing matplotlib, without a word, and no figure of the rows is drawn."""
    # "At once": ended by close()'s SIGTERM (exit 1 from its handler, or -15 before the
    # handler is in place), not by the SIGKILL that follows a 5 s join, nor by finishing.
    code = (
        "import time\n"
        "from uav_soil.campaign.runner import allow_fork\n"
        "allow_fork()\n"
        "from uav_soil.campaign import CampaignConfig\n"
        "from uav_soil.campaign.figure_drawer import FigureDrawer\n"
        f"with FigureDrawer({str(tmp_path)!r}, CampaignConfig(trials=1), processes=2) as d:\n"
        "    server = d._server\n"
        "    time.sleep(0.2)\n"
        "print(server.exitcode)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() in (["1"], [str(-signal.SIGTERM)]), r.stdout
    assert not r.stderr
    assert not list(tmp_path.glob("fig6*"))
