"""The Monte Carlo campaign of the paper: methods × visibilities × trials with common random
numbers, its summary, figures and the paper-fidelity report."""

from uav_soil.campaign.config import ABUNDANCE_BINS, PAPER_THETAS, CampaignConfig
from uav_soil.campaign.runner import COLUMNS, run_campaign, run_trial, trial_streams
from uav_soil.campaign.summary import summarize, wilson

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
