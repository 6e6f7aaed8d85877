"""PNG figures standing in for the paper's Figures 5–9 (matplotlib, Agg backend)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import itertools

import matplotlib.pyplot as plt
import numpy as np

from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.runner import Row
from uav_soil.campaign.summary import wilson
from uav_soil.world.camera import LEVELS
from uav_soil.world.visibility import VisibilityModel

__all__ = ["FIGURES", "write_figures"]

FIGURES = {
    "visibility": "fig5_visibility.png",
    "success": "fig6_success_vs_abundance.png",
    "steps": "fig7_steps_vs_abundance.png",
    "distance": "fig8_distance_vs_abundance.png",
    "failures": "fig9_failure_modes_sparse.png",
    "heuristic_lissajous": "fig9b_heuristic_lissajous_visibility.png",
}
"""Figure key -> file name inside the run directory."""

_EDGES = np.arange(0.0, 0.55, 0.05)


def _binned(rows: Sequence[Row], method: str, theta: float, value: str
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """x (bin centre), y, lo, hi per 5 % abundance bin for success / steps / distance."""
    xs, ys, los, his = [], [], [], []
    sel = [r for r in rows if r["method"] == method and r["theta"] == theta]
    # A bin with a handful of maps (measured abundance just under 5 %) is noise, not a point.
    min_n = 10 if len(sel) >= 500 else 1
    for lo_e, hi_e in itertools.pairwise(_EDGES):
        b = [r for r in sel if lo_e <= r["abundance"] < hi_e]
        if len(b) < min_n:
            continue
        found = [r for r in b if r["status"] == "found"]
        xs.append(100 * (lo_e + hi_e) / 2)
        if value == "success":
            lo, hi = wilson(len(found), len(b))
            ys.append(100 * len(found) / len(b))
            los.append(100 * lo)
            his.append(100 * hi)
        else:
            key = "steps" if value == "steps" else "distance"
            v = np.array([r[key] for r in found], float)
            m = float(v.mean()) if v.size else math.nan
            se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0
            ys.append(m)
            los.append(m - 1.96 * se)
            his.append(m + 1.96 * se)
    return np.array(xs), np.array(ys), np.array(los), np.array(his)


def _vs_abundance(rows: Sequence[Row], cfg: CampaignConfig, value: str, ylabel: str,
                  path: Path) -> None:
    fig, axes = plt.subplots(1, len(cfg.thetas), figsize=(5.5 * len(cfg.thetas), 4.2),
                             sharey=True, squeeze=False)
    for ax, theta in zip(axes[0], cfg.thetas, strict=True):
        for m in cfg.method_names:
            x, y, lo, hi = _binned(rows, m, theta, value)
            ax.plot(x, y, marker="o", ms=3, label=m)
            ax.fill_between(x, lo, hi, alpha=0.15)
        ax.set_title(f"theta = {theta}")
        ax.set_xlabel("soil abundance (%)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(ylabel)
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _visibility(cfg: CampaignConfig, path: Path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    levels = np.arange(LEVELS + 1)
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for theta in cfg.thetas:
        vm = VisibilityModel.preset(cfg.visibility, theta)
        rates = np.array([vm.error_rates(int(lv), rng, trials=400) for lv in levels])
        ax.plot(levels / LEVELS, 100 * rates[:, 0], marker="o", label=f"FN, theta {theta}")
        ax.plot(levels / LEVELS, 100 * rates[:, 1], marker="s", ls="--",
                label=f"FP, theta {theta}")
    ax.set_xlabel("normalised height zh")
    ax.set_ylabel("pixel error rate (%)")
    ax.set_title(f"Visibility model ({cfg.visibility})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _failures(rows: Sequence[Row], cfg: CampaignConfig, path: Path) -> None:
    labels, shares = [], []
    for m in cfg.method_names:
        for theta in cfg.thetas:
            b = [r for r in rows if r["method"] == m and r["theta"] == theta
                 and r["abundance"] < 0.15]
            n = max(1, len(b))
            labels.append(f"{m}\ntheta {theta}")
            shares.append([100 * sum(r["status"] == s for r in b) / n
                           for s in ("found", "truncated", "out_of_bounds")])
    arr = np.array(shares)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(labels)), 4.8))
    x = np.arange(len(labels))
    bottom = np.zeros(len(labels))
    for j, (name, colour) in enumerate((("found", "tab:green"), ("truncated", "tab:orange"),
                                        ("out of bounds", "tab:red"))):
        ax.bar(x, arr[:, j], bottom=bottom, label=name, color=colour)
        bottom += arr[:, j]
    ax.set_xticks(x, labels, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("share of episodes (%)")
    ax.set_title("Outcomes in sparse maps (< 15 % soil)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _heuristic_lissajous(rows: Sequence[Row], cfg: CampaignConfig, path: Path) -> None:
    method = "heuristic+lissajous"
    if method not in cfg.method_names:
        method = cfg.method_names[-1]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for theta in cfg.thetas:
        x, y, lo, hi = _binned(rows, method, theta, "success")
        axes[0].plot(x, y, marker="o", ms=3, label=f"theta {theta}")
        axes[0].fill_between(x, lo, hi, alpha=0.15)
        x, y, lo, hi = _binned(rows, method, theta, "steps")
        axes[1].plot(x, y, marker="o", ms=3, label=f"theta {theta}")
        axes[1].fill_between(x, lo, hi, alpha=0.15)
    axes[0].set_ylabel("success (%)")
    axes[1].set_ylabel("mean steps (successes)")
    for ax in axes:
        ax.set_xlabel("soil abundance (%)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{method} in both visibilities")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(out_dir: Path, rows: Sequence[Row], cfg: CampaignConfig) -> list[Path]:
    """Write every figure into ``out_dir``; returns the paths written."""
    paths = {k: out_dir / v for k, v in FIGURES.items()}
    _visibility(cfg, paths["visibility"], cfg.seed)
    _vs_abundance(rows, cfg, "success", "success (%)", paths["success"])
    _vs_abundance(rows, cfg, "steps", "mean steps (successes)", paths["steps"])
    _vs_abundance(rows, cfg, "distance", "mean distance, px (successes)", paths["distance"])
    _failures(rows, cfg, paths["failures"])
    _heuristic_lissajous(rows, cfg, paths["heuristic_lissajous"])
    return list(paths.values())
