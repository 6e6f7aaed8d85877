"""Summaries of a campaign: success rates with Wilson intervals, costs of successes and
failure-mode shares, per method × theta, overall and per abundance bin."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from uav_soil.campaign.config import ABUNDANCE_BINS, CampaignConfig
from uav_soil.campaign.runner import COLUMNS, Row
from uav_soil.errors import ConfigError

__all__ = ["abundance_bin", "read_rows", "summarize", "wilson", "write_rows",
           "write_summary"]

Z95 = 1.959963984540054
"""The two-sided 95 % normal quantile."""

_INT_COLS = ("trial", "map_draws", "steps", "final_level")
_FLOAT_COLS = ("theta", "abundance", "target_abundance", "distance", "final_x", "final_y")


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (``(nan, nan)`` when n = 0)."""
    if n < 0 or not 0 <= successes <= n:
        raise ConfigError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def abundance_bin(a: float) -> str:
    for label, lo, hi in ABUNDANCE_BINS:
        if lo <= a < hi:
            return label
    raise ConfigError(f"abundance {a} is outside [0, 1]")


def write_rows(path: Path, rows: Iterable[Row]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        for r in rows:
            # repr keeps every float exact, so equal runs give byte-identical files.
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})


def read_rows(path: Path) -> list[Row]:
    try:
        with path.open(newline="") as f:
            rows: list[Row] = []
            for r in csv.DictReader(f):
                row: Row = dict(r)
                for k in _INT_COLS:
                    row[k] = int(row[k])
                for k in _FLOAT_COLS:
                    row[k] = float(row[k])
                rows.append(row)
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError(f"cannot read campaign results {path}: {exc}") from exc
    return rows


def _cell(rows: Sequence[Row]) -> dict[str, Any]:
    n = len(rows)
    found = [r for r in rows if r["status"] == "found"]
    k = len(found)
    lo, hi = wilson(k, n)
    out: dict[str, Any] = {
        "n": n,
        "found": k,
        "success_rate": k / n if n else math.nan,
        "success_ci95": [lo, hi],
        "mean_steps_found": (sum(r["steps"] for r in found) / k) if k else math.nan,
        "mean_distance_found": (sum(r["distance"] for r in found) / k) if k else math.nan,
    }
    for status in ("truncated", "out_of_bounds"):
        c = sum(1 for r in rows if r["status"] == status)
        out[f"{status}_share"] = c / n if n else math.nan
        out[f"{status}_ci95"] = list(wilson(c, n))
    return out


def summarize(rows: Sequence[Row], cfg: CampaignConfig) -> dict[str, Any]:
    """``{"cells": [{method, theta, bin, n, success_rate, ...}]}`` with bin ``all`` and each
    abundance bin."""
    groups: dict[tuple[str, float, str], list[Row]] = {}
    for r in rows:
        for b in ("all", abundance_bin(r["abundance"])):
            groups.setdefault((r["method"], r["theta"], b), []).append(r)
    cells = []
    for theta in cfg.thetas:
        for m in cfg.method_names:
            for b in ("all", *(label for label, _, _ in ABUNDANCE_BINS)):
                cell = {"method": m, "theta": theta, "bin": b}
                cell.update(_cell(groups.get((m, theta, b), [])))
                cells.append(cell)
    trials = {r["trial"] for r in rows}
    return {"trials": len(trials), "episodes": len(rows), "seed": cfg.seed, "cells": cells}


def find_cell(summary: dict[str, Any], method: str, theta: float, b: str = "all"
              ) -> dict[str, Any]:
    for c in summary["cells"]:
        if c["method"] == method and c["theta"] == theta and c["bin"] == b:
            return c
    raise KeyError((method, theta, b))


def _pct(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{100 * v:.1f}"


def _num(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{v:.1f}"


def summary_markdown(summary: dict[str, Any], cfg: CampaignConfig) -> str:
    lines = [
        f"# Campaign summary: {summary['trials']} trials, {summary['episodes']} episodes, "
        f"seed {cfg.seed}",
        "",
        f"Generator `{cfg.generator}`, visibility `{cfg.visibility}`, on sighting "
        f"`{cfg.on_sighting}`, f means `{cfg.f_means}`, max steps {cfg.max_steps}, "
        f"Lissajous {cfg.lissajous_ratio}. Success is `found`; the interval is the 95 % Wilson "
        "score interval; steps and distance (map px, height as footprint side) are means over "
        "successes; failure shares are of all episodes.",
        "",
    ]
    for theta in cfg.thetas:
        lines += [f"## theta = {theta}", "",
                  "| method | abundance | n | success % | 95 % CI | steps | distance | "
                  "truncated % | out of bounds % |",
                  "|---|---|---:|---:|---|---:|---:|---:|---:|"]
        for c in summary["cells"]:
            if c["theta"] != theta:
                continue
            lo, hi = c["success_ci95"]
            lines.append(
                f"| {c['method']} | {c['bin']} | {c['n']} | {_pct(c['success_rate'])} | "
                f"{_pct(lo)}–{_pct(hi)} | {_num(c['mean_steps_found'])} | "
                f"{_num(c['mean_distance_found'])} | {_pct(c['truncated_share'])} | "
                f"{_pct(c['out_of_bounds_share'])} |")
        lines.append("")
    return "\n".join(lines)


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and math.isnan(v):
        return None
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    return v


def write_summary(out_dir: Path, summary: dict[str, Any], cfg: CampaignConfig) -> None:
    (out_dir / "summary.json").write_text(json.dumps(_jsonable(summary), indent=1) + "\n")
    (out_dir / "summary.md").write_text(summary_markdown(summary, cfg))
