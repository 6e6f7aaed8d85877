"""The campaign figures: every method gets its own marker and line style, new methods appear
by themselves, and each figure is written."""

from __future__ import annotations

from pathlib import Path

import cv2

from uav_soil._style import method_styles
from uav_soil.campaign import CampaignConfig, run_campaign
from uav_soil.campaign.figures import FIGURES, write_figures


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
