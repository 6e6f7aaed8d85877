"""Summaries of a campaign: success rates with Wilson intervals, costs of successes and
failure-mode shares, per method × theta, overall and per abundance bin; the full-knowledge
bound and each method's gap to it; and, with belief thetas, the belief × truth grid.

The method × theta cells use the episodes whose belief equals the world's theta (all of
them when the campaign has no ``belief_thetas``)."""

from __future__ import annotations

import csv
import json
import math
import operator
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from uav_soil.campaign.config import ABUNDANCE_BINS, CampaignConfig
from uav_soil.campaign.runner import COLUMNS, Row
from uav_soil.errors import ConfigError

__all__ = ["abundance_bin", "bound_markdown", "has_mismatch", "matched_rows", "mean_ci",
           "mismatch_markdown", "ratio_ci", "read_rows", "summarize", "wilson", "write_rows",
           "write_summary"]

Z95 = 1.959963984540054
"""The two-sided 95 % normal quantile."""

_INT_COLS = ("trial", "map_draws", "steps", "final_level")
_FLOAT_COLS = ("theta", "abundance", "target_abundance", "distance", "final_x", "final_y")
_OPTIONAL = {"belief_theta": float, "bound_steps": int, "bound_distance": float}
"""Columns older campaigns lack (belief = theta, no bound); empty = None."""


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
    """The rows as CSV, COLUMNS in order: a missing cell and None are empty, floats by repr
    (csv.writer's own conversions), so equal runs give byte-identical files."""
    known = set(COLUMNS)
    get = operator.itemgetter(*COLUMNS)

    def cells(r: Row) -> Any:
        if r.keys() == known:
            return get(r)
        if not r.keys() <= known:
            raise ValueError(f"row has columns not in COLUMNS: {sorted(r.keys() - known)}")
        return [r.get(k) for k in COLUMNS]

    # csv.writer rather than DictWriter: the same bytes in half the time
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(COLUMNS)
        w.writerows(map(cells, rows))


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
                for k, conv in _OPTIONAL.items():
                    v = row.get(k)
                    row[k] = conv(v) if v not in (None, "") else None
                if row["belief_theta"] is None:
                    row["belief_theta"] = row["theta"]
                rows.append(row)
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError(f"cannot read campaign results {path}: {exc}") from exc
    return rows


def mean_ci(values: Sequence[float], z: float = Z95) -> tuple[float, float, float]:
    """(mean, low, high): the normal interval of a mean (NaN when empty)."""
    n = len(values)
    if n == 0:
        return (math.nan, math.nan, math.nan)
    m = sum(values) / n
    if n == 1:
        return (m, math.nan, math.nan)
    var = sum((v - m) ** 2 for v in values) / (n - 1)
    half = z * math.sqrt(var / n)
    return (m, m - half, m + half)


def ratio_ci(num: Sequence[float], den: Sequence[float], z: float = Z95
             ) -> tuple[float, float, float]:
    """(ratio, low, high) of sum(num) / sum(den) over paired values, by the delta method."""
    n = len(num)
    if n != len(den):
        raise ConfigError("ratio_ci needs paired values")
    if n < 2 or sum(den) <= 0:
        return (math.nan, math.nan, math.nan)
    r = sum(num) / sum(den)
    dbar = sum(den) / n
    resid = [a - r * b for a, b in zip(num, den, strict=True)]
    var = sum(e * e for e in resid) / (n - 1)
    half = z * math.sqrt(var / n) / dbar
    return (r, r - half, r + half)


def _cell(rows: Sequence[Row]) -> dict[str, Any]:
    n = len(rows)
    found = [r for r in rows if r["status"] == "found"]
    k = len(found)
    lo, hi = wilson(k, n)
    steps = mean_ci([r["steps"] for r in found])
    out: dict[str, Any] = {
        "n": n,
        "found": k,
        "success_rate": k / n if n else math.nan,
        "success_ci95": [lo, hi],
        "mean_steps_found": steps[0],
        "mean_steps_ci95": [steps[1], steps[2]],
        "mean_distance_found": (sum(r["distance"] for r in found) / k) if k else math.nan,
    }
    # The gap to the full-knowledge bound, over the successes that have one.
    with_b = [r for r in found if r.get("bound_steps") is not None]
    gap = ratio_ci([r["steps"] for r in with_b], [r["bound_steps"] for r in with_b])
    out["mean_bound_steps_found"] = (sum(r["bound_steps"] for r in with_b) / len(with_b)
                                     if with_b else math.nan)
    out["gap_ratio"] = gap[0]
    out["gap_ratio_ci95"] = [gap[1], gap[2]]
    out["below_bound"] = sum(1 for r in with_b if r["steps"] < r["bound_steps"])
    for status in ("truncated", "out_of_bounds"):
        c = sum(1 for r in rows if r["status"] == status)
        out[f"{status}_share"] = c / n if n else math.nan
        out[f"{status}_ci95"] = list(wilson(c, n))
    return out


def _belief(r: Row) -> float:
    b = r.get("belief_theta")
    return float(r["theta"]) if b is None else float(b)


def matched_rows(rows: Sequence[Row]) -> list[Row]:
    """The episodes whose policy believed the world's theta (every episode of a campaign
    without ``belief_thetas``): what the tables and figures by theta are made of."""
    return [r for r in rows if _belief(r) == r["theta"]]


def has_mismatch(rows: Sequence[Row]) -> bool:
    """Whether any episode's belief differs from its world's theta."""
    return any(_belief(r) != r["theta"] for r in rows)


def _bins() -> tuple[str, ...]:
    return ("all", *(label for label, _, _ in ABUNDANCE_BINS))


def _bound(rows: Sequence[Row]) -> list[dict[str, Any]]:
    """The bound per abundance bin, one value per trial."""
    per_trial: dict[int, Row] = {}
    for r in rows:
        per_trial.setdefault(r["trial"], r)
    out = []
    for b in _bins():
        sel = [r for r in per_trial.values()
               if b == "all" or abundance_bin(r["abundance"]) == b]
        have = [r for r in sel if r.get("bound_steps") is not None]
        st = mean_ci([r["bound_steps"] for r in have])
        di = mean_ci([r["bound_distance"] for r in have])
        out.append({"bin": b, "trials": len(sel), "reachable": len(have),
                    "mean_steps": st[0], "mean_steps_ci95": [st[1], st[2]],
                    "mean_distance": di[0], "mean_distance_ci95": [di[1], di[2]]})
    return out


def _mismatch(rows: Sequence[Row], cfg: CampaignConfig) -> list[dict[str, Any]]:
    groups: dict[tuple[str, float, float, str], list[Row]] = {}
    for r in rows:
        for b in ("all", abundance_bin(r["abundance"])):
            groups.setdefault((r["method"], _belief(r), r["theta"], b), []).append(r)
    out = []
    for m in cfg.method_names:
        for belief in cfg.belief_thetas:
            for theta in cfg.thetas:
                for b in ("all", "<15%"):
                    cell = {"method": m, "belief": belief, "theta": theta, "bin": b}
                    cell.update(_cell(groups.get((m, belief, theta, b), [])))
                    out.append(cell)
    return out


def summarize(rows: Sequence[Row], cfg: CampaignConfig) -> dict[str, Any]:
    """``{"cells": [{method, theta, bin, n, success_rate, ...}], "bound": [...],
    "mismatch": [...]}``: cells with bin ``all`` and each abundance bin over the episodes
    whose belief is the world's theta; the bound per bin (one value per trial); and, with
    belief thetas, every method × belief × truth (bins ``all`` and ``<15%``)."""
    groups: dict[tuple[str, float, str], list[Row]] = {}
    for r in rows:
        if _belief(r) != r["theta"]:
            continue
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
    return {"trials": len(trials), "episodes": len(rows), "seed": cfg.seed, "cells": cells,
            "bound": _bound(rows), "mismatch": _mismatch(rows, cfg) if cfg.belief_thetas else []}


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


def _ci_txt(lo: float, hi: float, fmt: Any = _num) -> str:
    return "n/a" if math.isnan(lo) or math.isnan(hi) else f"{fmt(lo)}–{fmt(hi)}"


def _ratio(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{v:.2f}"


def summary_markdown(summary: dict[str, Any], cfg: CampaignConfig) -> str:
    beliefs = (f", belief thetas {', '.join(str(t) for t in cfg.belief_thetas)} (the tables "
               "by theta use belief = truth)") if cfg.belief_thetas else ""
    lines = [
        f"# Campaign summary: {summary['trials']} trials, {summary['episodes']} episodes, "
        f"seed {cfg.seed}",
        "",
        f"Generator `{cfg.generator}`, visibility `{cfg.visibility}`, on sighting "
        f"`{cfg.on_sighting}`, f means `{cfg.f_means}`, max steps {cfg.max_steps}, "
        f"Lissajous {cfg.lissajous_ratio}{beliefs}. Success is `found`; its interval is the "
        "95 % Wilson score interval; steps and distance (map px, height as footprint side) "
        "are means over successes (normal 95 % interval for steps); failure shares are of all "
        "episodes. *bound* is the mean full-knowledge limit over the same successes and *gap* "
        "the ratio of mean steps to it (delta-method 95 % interval).",
        "",
    ]
    for theta in cfg.thetas:
        lines += [f"## theta = {theta}", "",
                  "| method | abundance | n | success % | 95 % CI | steps | steps CI | "
                  "distance | truncated % | out of bounds % | bound | gap | gap CI |",
                  "|---|---|---:|---:|---|---:|---|---:|---:|---:|---:|---:|---|"]
        for c in summary["cells"]:
            if c["theta"] != theta:
                continue
            lo, hi = c["success_ci95"]
            slo, shi = c.get("mean_steps_ci95", [math.nan, math.nan])
            glo, ghi = c.get("gap_ratio_ci95", [math.nan, math.nan])
            lines.append(
                f"| {c['method']} | {c['bin']} | {c['n']} | {_pct(c['success_rate'])} | "
                f"{_pct(lo)}–{_pct(hi)} | {_num(c['mean_steps_found'])} | "
                f"{_ci_txt(slo, shi)} | "
                f"{_num(c['mean_distance_found'])} | {_pct(c['truncated_share'])} | "
                f"{_pct(c['out_of_bounds_share'])} | "
                f"{_num(c.get('mean_bound_steps_found', math.nan))} | "
                f"{_ratio(c.get('gap_ratio', math.nan))} | {_ci_txt(glo, ghi, _ratio)} |")
        lines.append("")
    lines += [bound_markdown(summary), ""]
    if summary.get("mismatch"):
        lines += [mismatch_markdown(summary), ""]
    return "\n".join(lines)


def bound_markdown(summary: dict[str, Any], heading: str = "##") -> str:
    """The full-knowledge bound section (for the summary and the fidelity report)."""
    lines = [
        f"{heading} The full-knowledge limit", "",
        "The fewest actions, and the shortest 3-D path, that reach a *true find* (the found "
        "test on the noise-free view) knowing the map, under the action model every method "
        "obeys: |dx|, |dy| <= 88 px and one level per action (the env's action box). It is "
        "max(levels to descend, ceil(Chebyshev distance to the nearest true find / 88)): from "
        "zh = 0.5 at least 5 actions. A lower bound on every true find; the camera's false "
        "positives can end an episode `found` just short of one, which the *below bound* "
        "column counts (finds in fewer steps than the bound). One value per map.", "",
        "| abundance | maps | reachable | bound steps | 95 % CI | bound distance px | 95 % CI |",
        "|---|---:|---:|---:|---|---:|---|"]
    for b in summary.get("bound", []):
        lines.append(
            f"| {b['bin']} | {b['trials']} | {b['reachable']} | {_num(b['mean_steps'])} | "
            f"{_ci_txt(b['mean_steps_ci95'][0], b['mean_steps_ci95'][1], _ratio)} | "
            f"{_num(b['mean_distance'])} | "
            f"{_ci_txt(b['mean_distance_ci95'][0], b['mean_distance_ci95'][1])} |")
    lines.append("")
    lines += ["| method | theta | steps | bound | gap (steps / bound) | 95 % CI | below bound |",
              "|---|---:|---:|---:|---:|---|---:|"]
    for c in summary["cells"]:
        if c["bin"] != "all":
            continue
        glo, ghi = c.get("gap_ratio_ci95", [math.nan, math.nan])
        lines.append(f"| {c['method']} | {c['theta']} | {_num(c['mean_steps_found'])} | "
                     f"{_num(c.get('mean_bound_steps_found', math.nan))} | "
                     f"{_ratio(c.get('gap_ratio', math.nan))} | {_ci_txt(glo, ghi, _ratio)} | "
                     f"{c.get('below_bound', 0)} |")
    return "\n".join(lines)


def mismatch_markdown(summary: dict[str, Any], heading: str = "##") -> str:
    """The belief × truth table (empty string without belief thetas)."""
    cells = summary.get("mismatch", [])
    if not cells:
        return ""
    lines = [f"{heading} Wrong belief: the policy's theta against the world's", "",
             "Success (95 % Wilson interval) and mean steps of successes (normal 95 % "
             "interval), all maps and maps with < 15 % soil.", "",
             "| method | belief | world | success % | 95 % CI | steps | steps CI | "
             "success < 15 % | 95 % CI |",
             "|---|---:|---:|---:|---|---:|---|---:|---|"]
    sparse = {(c["method"], c["belief"], c["theta"]): c for c in cells if c["bin"] == "<15%"}
    for c in cells:
        if c["bin"] != "all":
            continue
        sp = sparse[(c["method"], c["belief"], c["theta"])]
        lo, hi = c["success_ci95"]
        slo, shi = c["mean_steps_ci95"]
        plo, phi = sp["success_ci95"]
        lines.append(f"| {c['method']} | {c['belief']} | {c['theta']} | "
                     f"{_pct(c['success_rate'])} | {_pct(lo)}–{_pct(hi)} | "
                     f"{_num(c['mean_steps_found'])} | {_ci_txt(slo, shi)} | "
                     f"{_pct(sp['success_rate'])} | {_pct(plo)}–{_pct(phi)} |")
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
