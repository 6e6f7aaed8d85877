"""PNG figures standing in for the paper's Figures 5–9 (matplotlib, Agg backend): what each
figure shows. Who draws them, and when, is :mod:`uav_soil.campaign.figure_drawer`'s.

matplotlib is imported only where a figure is drawn.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uav_soil._style import MethodStyle, method_styles
from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.runner import Row
from uav_soil.campaign.summary import wilson
from uav_soil.world.camera import LEVELS
from uav_soil.world.visibility import VisibilityModel

__all__ = ["FIGURES", "INTERVALS", "M_PER_PX", "draw"]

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
    edges = _EDGES.tolist()
    groups: list[list[Row]] = [[] for _ in edges[1:]]
    for r in sel:  # one pass: bin i holds edges[i] <= abundance < edges[i + 1]
        i = bisect.bisect_right(edges, r["abundance"]) - 1
        if 0 <= i < len(groups):
            groups[i].append(r)
    for (lo_e, hi_e), b in zip(itertools.pairwise(_EDGES), groups, strict=True):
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


M_PER_PX = 0.1
"""Metres per map pixel of the paper missions (a 1000 px map is a 100 m field): distances in
the figures are map px × this, and the axis says so."""
INTERVALS = {
    "success": "bars: 95 % Wilson interval",
    "steps": "bars: 95 % normal interval of the mean",
    "distance": "bars: 95 % normal interval of the mean",
}
"""What the error bars of each per-abundance figure mean (also in its caption)."""
_DPI = 110
_PAD = 0.15
"""Inches between a figure's edge (or the next axes) and the y labels: tight_layout's default
pad (1.08 × the 10 pt font)."""


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _place_row(fig: Any, axes: Sequence[Any], *, top: float, bottom: float,
               gap: float = _PAD) -> None:
    """Lay out a row of axes: fixed margins in inches at the ``top`` and ``bottom``; the left
    and right margins and the gaps fitted to the y tick labels and label of each axes and the
    x tick labels sticking out of its right edge, plus ``_PAD`` at the figure's edges and
    ``gap`` between axes.

    What tight_layout did, for the only things that vary here, without measuring every
    artist; the figure then also has no layout engine left for savefig to run again."""
    w_in, h_in = fig.get_size_inches()
    fig.subplots_adjust(left=0.1, right=0.9, top=1 - top / h_in, bottom=bottom / h_in)
    renderer = fig.canvas.get_renderer()
    lefts, rights = [], []
    for ax in axes:
        box = ax.get_window_extent(renderer)
        y = ax.yaxis.get_tightbbox(renderer)
        x = ax.xaxis.get_tightbbox(renderer)
        lefts.append(0.0 if y is None else max(0.0, (box.x0 - y.x0) / fig.dpi))
        rights.append(0.0 if x is None else max(0.0, (x.x1 - box.x1) / fig.dpi))
    left, right = lefts[0] + _PAD, rights[-1] + _PAD
    n = len(axes)
    between = max((r + lf for r, lf in zip(rights, lefts[1:], strict=False)), default=0.0) + gap
    width = (w_in - left - right - (n - 1) * between) / n
    fig.subplots_adjust(left=left / w_in, right=1 - right / w_in,
                        wspace=between / width if n > 1 else 0.0)


def _note(fig: Any, text: str) -> None:
    fig.text(0.5, 0.005, text, ha="center", va="bottom", fontsize=8, color="0.3")


def _legend_below(fig: Any, ax: Any, ncol: int) -> None:
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=9, frameon=False,
               bbox_to_anchor=(0.5, 0.04))


def _errorbars(ax: Any, x: np.ndarray, y: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               st: MethodStyle, label: str) -> None:
    err = np.nan_to_num(np.clip(np.vstack((y - lo, hi - y)), 0.0, None))
    ax.errorbar(x, y, yerr=err, color=st.colour, marker=st.marker,
                ms=st.marker_size, mfc="white", mew=1.4, ls=st.line, lw=1.4, capsize=2.5,
                elinewidth=0.9, label=label)


def _visibility_word(theta: float, thetas: Sequence[float]) -> str:
    """The panel title's qualifier: high for the largest of several thetas, low for the
    smallest, intermediate between; none for a single theta."""
    if len(set(thetas)) < 2:
        return ""
    word = ("high" if theta == max(thetas) else "low" if theta == min(thetas)
            else "intermediate")
    return f" ({word} visibility)"


def _each(thetas: Sequence[float]) -> str:
    return "both visibilities" if len(thetas) == 2 else (
        "each visibility" if len(thetas) > 2 else f"θ = {thetas[0]}")


def _vs_abundance(rows: Sequence[Row], cfg: CampaignConfig, value: str, ylabel: str,
                  path: Path, scale: float = 1.0) -> None:
    plt = _pyplot()
    methods = cfg.method_names
    styles = method_styles(methods)
    fig, axes = plt.subplots(1, len(cfg.thetas), figsize=(5.6 * len(cfg.thetas), 5.0),
                             sharey=True, squeeze=False)
    # Methods sit side by side within each 5-point bin so that equal values stay visible.
    width = 2.5
    lows = []
    for ax, theta in zip(axes[0], cfg.thetas, strict=True):
        for i, m in enumerate(methods):
            x, y, lo, hi = _binned(rows, m, theta, value)
            if not x.size:
                continue
            dx = (i - (len(methods) - 1) / 2) * width / max(1, len(methods) - 1)
            _errorbars(ax, x + dx, y * scale, lo * scale, hi * scale, styles[m], m)
            lows.append(float(np.nanmin(lo * scale)))
        ax.set_title(f"θ = {theta}{_visibility_word(theta, cfg.thetas)}", fontsize=11)
        ax.set_xlabel("soil abundance of the map (%)", fontsize=10)
        ax.set_xticks(100 * _EDGES)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=9)
    if value == "success" and lows:
        axes[0][0].set_ylim(max(0.0, min(lows) - 2.0), 101.0)
    elif lows:
        from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

        # steps and distance span more than a decade: a log axis keeps the cheap methods apart
        axes[0][0].set_yscale("log")
        axes[0][0].yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        axes[0][0].yaxis.set_major_formatter(ScalarFormatter())
        axes[0][0].yaxis.set_minor_formatter(NullFormatter())
    axes[0][0].set_ylabel(ylabel, fontsize=10)
    _legend_below(fig, axes[0][0], ncol=min(len(methods), 3))
    _note(fig, f"Points: 5-point abundance bins (bins with < 10 maps left out), offset "
          f"sideways per method; {INTERVALS[value]}"
          + (" (successes only)." if value != "success" else "."))
    n_rows = math.ceil(len(methods) / 3)
    # the legend's rows and the note below the axes, then the x tick labels and label
    _place_row(fig, axes[0], top=0.35,
               bottom=5.0 * (0.06 + 0.045 * n_rows) + 0.57, gap=0.2)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def _visibility(cfg: CampaignConfig, path: Path, seed: int) -> None:
    plt = _pyplot()
    rng = np.random.default_rng(seed)
    levels = np.arange(LEVELS + 1)
    zh = levels / LEVELS
    fig, (fn_ax, fp_ax) = plt.subplots(1, 2, figsize=(10, 4.4))
    rates = {}
    for theta in cfg.thetas:
        vm = VisibilityModel.preset(cfg.visibility, theta)
        rates[theta] = np.array([vm.error_rates(int(lv), rng, trials=400) for lv in levels])
    styles = method_styles([f"θ = {t}" for t in cfg.thetas])
    for theta in cfg.thetas:
        st = styles[f"θ = {theta}"]
        fn_ax.plot(zh, 100 * rates[theta][:, 0], color=st.colour, marker=st.marker,
                   ls=st.line, ms=st.marker_size, mfc="white", mew=1.4, label=f"θ = {theta}")
    fp = [100 * rates[t][:, 1] for t in cfg.thetas]
    coincide = len(fp) > 1 and float(np.max(np.ptp(np.vstack(fp), axis=0))) < 0.3
    for theta, curve in zip(cfg.thetas, fp, strict=True):
        st = styles[f"θ = {theta}"]
        label = (f"θ = {theta}" + (" (curves coincide)" if coincide
                                   and theta == cfg.thetas[0] else ""))
        fp_ax.plot(zh, curve, color=st.colour, marker=st.marker, ls=st.line,
                   ms=st.marker_size + (3 if coincide and theta == cfg.thetas[0] else 0),
                   mfc="white", mew=1.4, label=label)
    fn_ax.set_title("missed soil (false negatives)", fontsize=11)
    fp_ax.set_title("phantom soil (false positives)", fontsize=11)
    fn_ax.set_ylim(-2, 102)
    fp_ax.set_ylim(0, max(3.0, 1.3 * float(np.max(fp))))
    for ax in (fn_ax, fp_ax):
        ax.set_xlabel("normalised height zh (0 = lowest level)", fontsize=10)
        ax.set_ylabel("share of pixels (%)", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=9, loc="lower center" if ax is fp_ax else "center right")
    fig.suptitle(f"Visibility model ({cfg.visibility} constants), 400 simulated views per "
                 "height", fontsize=11)
    _place_row(fig, (fn_ax, fp_ax), top=0.65, bottom=0.585)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


_OUTCOMES = (("found", "found", "#009E73", ""), ("truncated", "truncated (looping)", "#E69F00",
                                                   "//"),
             ("out_of_bounds", "out of bounds", "#D55E00", "xx"))


def _failures(rows: Sequence[Row], cfg: CampaignConfig, path: Path) -> None:
    plt = _pyplot()
    labels, shares, counts = [], [], []
    for m in cfg.method_names:
        for theta in cfg.thetas:
            b = [r for r in rows if r["method"] == m and r["theta"] == theta
                 and r["abundance"] < 0.15]
            n = max(1, len(b))
            labels.append(f"{m}, θ = {theta}")
            counts.append(len(b))
            shares.append([100 * sum(r["status"] == s for r in b) / n
                           for s, _, _, _ in _OUTCOMES])
    arr = np.array(shares)
    fig, ax = plt.subplots(figsize=(9, 0.42 * len(labels) + 1.8))
    y = np.arange(len(labels))[::-1]
    left = np.zeros(len(labels))
    for j, (_, name, colour, hatch) in enumerate(_OUTCOMES):
        ax.barh(y, arr[:, j], left=left, label=name, color=colour, hatch=hatch,
                edgecolor="white", height=0.75)
        for yi, lft, w in zip(y, left, arr[:, j], strict=True):
            if w >= 4:
                ax.text(lft + w / 2, yi, f"{w:.0f} %", ha="center", va="center", fontsize=8,
                        color="white" if j == 0 else "black")
        left += arr[:, j]
    ax.set_yticks(y, labels, fontsize=9)
    ax.set_xlim(0, 100)
    ax.set_xlabel("share of episodes (%)", fontsize=10)
    per_bar = (f"{min(counts)}" if min(counts) == max(counts)
               else f"{min(counts)}–{max(counts)}")
    ax.set_title(f"Outcomes in sparse maps (< 15 % soil, {per_bar} maps per bar)", fontsize=11)
    _place_row(fig, (ax,), top=0.35, bottom=1.085)
    # the legend 0.65 in below the axes, clear of the x label whatever the number of bars
    ax_h = fig.subplotpars.top - fig.subplotpars.bottom
    ax.legend(fontsize=9, loc="upper center", ncol=3, frameon=False,
              bbox_to_anchor=(0.5, -0.65 / (ax_h * fig.get_size_inches()[1])))
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def _heuristic_lissajous(rows: Sequence[Row], cfg: CampaignConfig, path: Path) -> None:
    plt = _pyplot()
    method = "heuristic+lissajous"
    if method not in cfg.method_names:
        method = cfg.method_names[-1]
    styles = method_styles([f"θ = {t}" for t in cfg.thetas])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    for theta in cfg.thetas:
        st = styles[f"θ = {theta}"]
        for ax, value in zip(axes, ("success", "steps"), strict=True):
            x, y, lo, hi = _binned(rows, method, theta, value)
            if x.size:
                i = cfg.thetas.index(theta)
                dx = 0.8 * (i - (len(cfg.thetas) - 1) / 2) / max(1, len(cfg.thetas) - 1)
                _errorbars(ax, x + dx, y, lo, hi, st, f"θ = {theta}")
    axes[0].set_ylabel("success (%)", fontsize=10)
    axes[1].set_ylabel("mean steps of successes", fontsize=10)
    for ax in axes:
        ax.set_xlabel("soil abundance of the map (%)", fontsize=10)
        ax.set_xticks(100 * _EDGES)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=9)
    fig.suptitle(f"{method} in {_each(cfg.thetas)}", fontsize=11)
    _note(fig, "Points: 5-point abundance bins; bars: 95 % Wilson interval (success), 95 % "
          "normal interval of the mean (steps).")
    _place_row(fig, axes, top=0.453, bottom=0.777)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def draw(key: str, out_dir: Path, rows: Sequence[Row], cfg: CampaignConfig) -> None:
    """Draw figure ``key`` of FIGURES into ``out_dir`` (``rows``: the matched episodes)."""
    path = out_dir / FIGURES[key]
    if key == "visibility":
        _visibility(cfg, path, cfg.seed)
    elif key == "success":
        _vs_abundance(rows, cfg, "success", "success (%)", path)
    elif key == "steps":
        _vs_abundance(rows, cfg, "steps", "mean steps of successes", path)
    elif key == "distance":
        _vs_abundance(rows, cfg, "distance",
                      f"mean distance of successes (m, at {M_PER_PX} m/px)", path,
                      scale=M_PER_PX)
    elif key == "failures":
        _failures(rows, cfg, path)
    else:
        _heuristic_lissajous(rows, cfg, path)
