"""The paper-fidelity report: claims C1–C7 checked against a campaign, and the ambiguities of
the paper with the default chosen and the option that selects the literal reading.

Generated, never hand-edited: ``uav-soil fidelity RUN_DIR --out docs/paper-fidelity.md``.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uav_soil.campaign.claims import SPARSE, Claim, _ci, _Data, _p, evaluate_claims
from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.figure_drawer import write_figures
from uav_soil.campaign.figures import FIGURES, INTERVALS, M_PER_PX, _each
from uav_soil.campaign.runner import Row
from uav_soil.campaign.summary import bound_markdown, has_mismatch, mismatch_markdown, read_rows
from uav_soil.errors import ConfigError
from uav_soil.search.episode import EpisodeConfig

__all__ = ["AMBIGUITIES", "Claim", "bound_note", "evaluate_claims", "fidelity_markdown",
           "mismatch_note", "write_fidelity"]

AMBIGUITIES: tuple[tuple[str, str, str], ...] = (
    ("Noise dtype before the blur",
     "uint8 white noise cast to float32 before GaussianBlur(sigma 25)",
     "not selectable: a uint8 blur leaves ~8 grey levels and cannot reach abundances "
     "between ~2 % and ~47 %"),
    ("Map generator cost",
     "`fast`: the same Gaussian field drawn at 1/5 resolution and upsampled (statistics "
     "checked against the literal one in tests/campaign)",
     "`--generator literal` (full-resolution blur, normalise, quantile threshold, close)"),
    ("Abundance", "target a ~ U(0.05, 0.50), reported as measured after closing; bins < 15 %, "
     "15–30 %, ≥ 30 %", "fixed"),
    ("Spawning in soil", "redraw the map with the same target abundance", "fixed"),
    ("Visibility constants (Eq. 8)",
     "t = 40, noise image 1.5 % pixels at 255, sd(nu) = 0.02 (reproduce the Fig. 5 caption)",
     "`--visibility paper` (variance 0.15, sd 0.387)"),
    ("\"Spotted\"", "the largest external contour has area > 0",
     "not selectable: \"any soil pixel\" never uses the pattern with 1–2 % false positives"),
    ("Height change on a sighting", "descend one level (the text: \"lower its height\")",
     "`--on-sighting ascend` (Algorithm 1; 0 % success)"),
    ("Meaning of f = sigmoid(zh/theta)", "probability of diving (Algorithm 1)",
     "`--f-means explore` (Eq. 4; 0 % success at theta 0.2)"),
    ("Footprint", "side 25·(1 + 2.5 zh) px, round half up, resized to 25² with INTER_AREA; "
     "outside the map is not soil", "fixed"),
    ("Expanding square spacing", "d = footprint at zh = 0 (25 px), no overlap", "fixed"),
    ("Lissajous", "a:b = 3:4, delta = 0, A = 480 px, 408 points over one period",
     "`--lissajous-ratio golden` (irrational a/b ≈ 0.809, Steckenrider et al.)"),
    ("Naive baselines", "follow the pattern descending one level per step to zh = 0", "fixed"),
    ("Termination", "found: zh < 0.1 and > 95 % soil in the binary scan; truncated after 300 "
     "actions; out of bounds when the commanded position leaves the map",
     "`--max-steps N`"),
    ("Distance", "3-D path length, height as footprint side (one level = 6.25 px)", "fixed"),
    ("Indefinite looping", "the paper's heuristic is run unchanged (it loops); "
     "`ours+lissajous` is our fix, reported beside it",
     "`--methods` chooses which methods run"),
)
"""(ambiguity, our default, the option that selects the literal reading or why none)."""


def _command(cfg: CampaignConfig) -> str:
    """The experiment command line that reproduces ``cfg`` (non-default options only)."""
    default = CampaignConfig()
    parts = ["uav-soil experiment", f"--trials {cfg.trials}", f"--seed {cfg.seed}"]
    if cfg.method_names != default.method_names:
        parts.append("--methods " + " ".join(cfg.method_names))
    if cfg.thetas != default.thetas:
        parts.append("--thetas " + " ".join(str(t) for t in cfg.thetas))
    if cfg.belief_thetas:
        parts.append("--belief-thetas " + " ".join(str(t) for t in cfg.belief_thetas))
    for name in ("generator", "visibility", "on_sighting", "f_means", "max_steps",
                 "lissajous_ratio"):
        v = getattr(cfg, name)
        if v != getattr(default, name):
            parts.append(f"--{name.replace('_', '-')} {v}")
    return " ".join(parts)


def bound_note(rows: Sequence[Row], summary: dict[str, Any]) -> str:
    """What the bound amounts to on this campaign's maps and which method comes closest,
    from the numbers."""
    per_trial: dict[int, int | None] = {}
    for r in rows:
        per_trial.setdefault(r["trial"], r.get("bound_steps"))
    have = [v for v in per_trial.values() if v is not None]
    if not have:
        return ("No episode of this campaign carries the bound (`bound_steps` is empty: a "
                "campaign from before it), so there is no gap to report.")
    lo, hi = min(have), max(have)
    descent = EpisodeConfig().start_level - EpisodeConfig().found_max_level
    missing = len(per_trial) - len(have)
    unreach = (f" {missing} of the {len(per_trial)} maps have no true find within the step "
               "limit and no bound." if missing else "")
    if lo == hi:
        why = (f" That is the {descent} levels from the start height down to the found "
               "height: no map needs more flight than the descent allows, so the start height, "
               "not the map, sets the bound"
               if lo == descent else "")
        text = (f"On every one of the {len(have)} maps with a true find the bound is **{lo} "
                f"actions**.{why}{'.' if why else ''} The gap ratio is therefore simply a "
                f"method's mean steps of successes ÷ {lo}; it measures the search, not the "
                "distance to the soil (the bound's distance column does vary by map)."
                + unreach)
    else:
        text = (f"Over the {len(have)} maps with a true find the bound ranges from {lo} to "
                f"{hi} actions." + unreach)
    best = []
    for theta in sorted({c["theta"] for c in summary["cells"]}, reverse=True):
        cells = [c for c in summary["cells"] if c["theta"] == theta and c["bin"] == "all"
                 and not math.isnan(c.get("gap_ratio", math.nan))]
        if cells:
            c = min(cells, key=lambda c: c["gap_ratio"])
            glo, ghi = c["gap_ratio_ci95"]
            best.append(f"{c['method']} at theta {theta} ({c['gap_ratio']:.2f} "
                        f"[{glo:.2f}, {ghi:.2f}])")
    if best:
        text += " Closest to the limit: " + "; ".join(best) + "."
    return text


def mismatch_note(summary: dict[str, Any]) -> str:
    """Each method's worst success with a wrong belief, from the numbers."""
    parts = []
    cells = [c for c in summary.get("mismatch", []) if c["bin"] == "all" and c["n"]
             and c["belief"] != c["theta"]]
    every = [c for c in summary.get("mismatch", []) if c["bin"] == "all" and c["n"]]
    for m in dict.fromkeys(c["method"] for c in cells):
        c = min((c for c in cells if c["method"] == m), key=lambda c: c["success_rate"])
        lo, hi = c["success_ci95"]
        same = len({(x["found"], x["n"]) for x in every if x["method"] == m}) == 1
        where = ("the same in every cell, right belief included" if same
                 else f"belief {c['belief']}, world {c['theta']}")
        parts.append(f"{m} {_p(c['success_rate'])} [{_p(lo)}, {_p(hi)}] ({where})")
    if not parts:
        return ""
    return "Lowest success with a wrong belief, per method: " + "; ".join(parts) + "."


def fidelity_markdown(rows: Sequence[Row], cfg: CampaignConfig, meta: dict[str, Any],
                      figure_dir: str) -> str:
    claims = evaluate_claims(rows, cfg)
    d = _Data(rows, cfg)
    trials = len({r["trial"] for r in rows})
    mismatch = has_mismatch(rows)
    beliefs = (f", belief thetas {', '.join(str(t) for t in cfg.belief_thetas)} (every "
               "belief in every world; the claims, the tables by theta and the figures use "
               "the episodes whose belief is the world's theta, the mismatch table every pair)"
               if cfg.belief_thetas else "")
    lines = [
        "# Paper fidelity",
        "",
        "<!-- Generated by `uav-soil fidelity`; do not edit by hand. -->",
        "",
        f"Generated from a campaign of **{trials} trials** ({len(rows)} episodes), root seed "
        f"{cfg.seed}, methods {', '.join(cfg.method_names)}, theta "
        f"{', '.join(str(t) for t in cfg.thetas)}{beliefs}, generator `{cfg.generator}`, "
        "visibility "
        f"`{cfg.visibility}`. Reproduce with `{_command(cfg)} --out RUN_DIR` "
        "then `uav-soil fidelity RUN_DIR --out docs/paper-fidelity.md`. Intervals are 95 % "
        "(Wilson for proportions, normal for means and differences).",
        "",
        "## Claims",
        "",
        "| claim | verdict | ours |",
        "|---|---|---|",
    ]
    for c in claims:
        lines.append(f"| **{c.key}** {c.text} | {c.verdict} | {c.ours} |")
    lines += ["", "### Reasoning", ""]
    for c in claims:
        lines.append(f"- **{c.key} ({c.verdict}).** {c.reasoning}")
    lines += ["", "## Success by method", "",
              "| method | theta | success (all) | success (< 15 %) | steps of successes (all) | "
              "distance px (all) | truncated | out of bounds |",
              "|---|---:|---|---|---|---:|---:|---:|"]
    for t in cfg.thetas:
        for m in cfg.method_names:
            a, s = d.cell(m, t), d.cell(m, t, SPARSE)
            slo, shi = a["mean_steps_ci95"]
            steps = (f"{a['mean_steps_found']:.1f}" + ("" if math.isnan(slo) else
                                                        f" [{slo:.1f}, {shi:.1f}]"))
            lines.append(f"| {m} | {t} | {_ci(a)} | {_ci(s)} | {steps} | "
                         f"{a['mean_distance_found']:.0f} | {_p(a['truncated_share'])} | "
                         f"{_p(a['out_of_bounds_share'])} |")
    lines += ["", bound_markdown(d.summary), "", bound_note(d.rows, d.summary)]
    if mismatch:
        lines += ["", mismatch_markdown(d.summary)]
        note = mismatch_note(d.summary)
        if note:
            lines += ["", note]
    lines += ["", "## Ambiguities and the defaults chosen", "",
              "| ambiguity | default | literal reading |", "|---|---|---|"]
    for name, default, literal in AMBIGUITIES:
        lines.append(f"| {name} | {default} | {literal} |")
    lines += ["", "## Figures", ""]
    captions = {
        "visibility": "Fig. 5 stand-in: the visibility model — share of soil pixels missed "
                      "(left) and of empty pixels read as soil (right) against height, for "
                      "each theta, from 400 simulated views per height.",
        "success": "Fig. 6 stand-in: success against the map's soil abundance (5-point bins), "
                   f"one panel per theta; {INTERVALS['success']}.",
        "steps": "Fig. 7 stand-in: mean steps of the successful episodes against abundance "
                 f"(log axis); {INTERVALS['steps']}.",
        "distance": "Fig. 8 stand-in: mean distance flown by the successful episodes against "
                    f"abundance, in metres at {M_PER_PX} m per map pixel (the paper map, "
                    f"1000 px = 100 m; log axis); {INTERVALS['distance']}.",
        "failures": "Fig. 9 stand-in: how the episodes on sparse maps (< 15 % soil) end, per "
                    "method and theta.",
        "heuristic_lissajous": f"heuristic+Lissajous in {_each(cfg.thetas)}: success (95 % "
                               "Wilson interval) and mean steps of successes (95 % normal "
                               "interval) against abundance.",
    }
    for key, name in FIGURES.items():
        lines += [f"![{captions[key]}]({figure_dir}/{name})", "", f"*{captions[key]}*", ""]
    versions = meta.get("versions", {})
    if versions:
        lines += ["## Environment", "",
                  ", ".join(f"{k} {v}" for k, v in versions.items()), ""]
    return "\n".join(lines)


def write_fidelity(run_dir: Path, out: Path) -> Path:
    """Read a campaign directory, write the report to ``out`` and its figures beside it."""
    cfg_path, csv_path = run_dir / "config.json", run_dir / "results.csv"
    if not cfg_path.is_file() or not csv_path.is_file():
        raise ConfigError(f"{run_dir} is not a campaign directory (needs config.json and "
                          "results.csv from `uav-soil experiment`)")
    try:
        meta = json.loads(cfg_path.read_text())
        cfg = CampaignConfig.from_json(meta["config"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"cannot read {cfg_path}: {exc}") from exc
    rows = read_rows(csv_path)
    if not rows:
        raise ConfigError(f"{csv_path} holds no episodes")
    if not all((run_dir / f).is_file() for f in FIGURES.values()):
        write_figures(run_dir, rows, cfg)
    fig_dir = out.parent / "figures"
    try:
        fig_dir.mkdir(parents=True, exist_ok=True)
        for name in FIGURES.values():
            shutil.copyfile(run_dir / name, fig_dir / name)
        out.write_text(fidelity_markdown(rows, cfg, meta, "figures"))
    except OSError as exc:
        raise ConfigError(f"cannot write {out}: {exc}") from exc
    return out

