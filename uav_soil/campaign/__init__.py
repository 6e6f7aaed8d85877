"""The Monte Carlo campaign of the paper: methods × visibilities × trials with common random
numbers, its summary, figures and the paper-fidelity report.

Names are imported on first use, so that ``uav-soil`` subcommands which do not run a campaign
do not pay for numba and matplotlib.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "ABUNDANCE_BINS",
    "COLUMNS",
    "PAPER_THETAS",
    "CampaignConfig",
    "run_campaign",
    "run_trial",
    "summarize",
    "trial_streams",
    "wilson",
]

_WHERE = {
    "ABUNDANCE_BINS": "config", "PAPER_THETAS": "config", "CampaignConfig": "config",
    "COLUMNS": "runner", "run_campaign": "runner", "run_trial": "runner",
    "trial_streams": "runner", "summarize": "summary", "wilson": "summary",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"uav_soil.campaign.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'uav_soil.campaign' has no attribute {name!r}")
