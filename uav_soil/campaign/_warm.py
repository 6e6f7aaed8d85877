"""Imported by the campaign's fork server: compiles (or loads from numba's cache) the fast
episode loop once, so that every worker forked from the server starts warm."""

from __future__ import annotations

import cv2

# No OpenCV thread pool in the server: a child forked from a process whose pool ran can
# deadlock in its first cv2 call. The workers run single-threaded anyway.
cv2.setNumThreads(0)

from uav_soil.campaign.config import CampaignConfig  # noqa: E402
from uav_soil.campaign.runner import run_trial  # noqa: E402

run_trial(CampaignConfig(trials=1, seed=0, methods=("lissajous", "heuristic+lissajous"),
                         thetas=(0.7,), max_steps=3), 0)
