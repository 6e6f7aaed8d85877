"""The paper-fidelity report: claims C1–C7 checked against a campaign, and the ambiguities of
the paper with the default chosen and the option that selects the literal reading.

Generated, never hand-edited: ``uav-soil fidelity RUN_DIR --out docs/paper-fidelity.md``.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.figures import FIGURES, write_figures
from uav_soil.campaign.runner import Row
from uav_soil.campaign.summary import Z95, find_cell, read_rows, summarize
from uav_soil.errors import ConfigError

__all__ = ["AMBIGUITIES", "Claim", "evaluate_claims", "fidelity_markdown", "write_fidelity"]

HIGH, LOW = 0.7, 0.2
SPARSE = "<15%"
ES, LI = "expanding_square", "lissajous"
H_ES, H_LI, OURS = "heuristic+expanding_square", "heuristic+lissajous", "ours+lissajous"


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and what the campaign says about it."""

    key: str
    """C1..C7."""
    text: str
    """The claim, as NOTES.md states it."""
    verdict: str
    """``holds``, ``partly``, ``does not hold`` or ``not evaluated``."""
    ours: str
    """Our numbers with their 95 % intervals."""
    reasoning: str
    """Why it holds or not."""


def _p(v: float | None) -> str:
    return "n/a" if v is None or math.isnan(v) else f"{100 * v:.1f} %"


def _ci(c: dict[str, Any]) -> str:
    lo, hi = c["success_ci95"]
    return f"{_p(c['success_rate'])} [{_p(lo)}, {_p(hi)}]"


def _mean_ci(rows: Sequence[Row], key: str) -> tuple[float, float]:
    """Mean of ``key`` over successes and the half-width of its 95 % normal interval."""
    v = [float(r[key]) for r in rows if r["status"] == "found"]
    if not v:
        return math.nan, math.nan
    m = sum(v) / len(v)
    if len(v) < 2:
        return m, math.nan
    var = sum((x - m) ** 2 for x in v) / (len(v) - 1)
    return m, Z95 * math.sqrt(var / len(v))


def _diff_ci(k1: int, n1: int, k2: int, n2: int) -> tuple[float, float]:
    """p1 - p2 and the half-width of its 95 % Wald interval (unpaired, so conservative for
    the positively correlated common-random-number pairs)."""
    p1, p2 = k1 / n1, k2 / n2
    return p1 - p2, Z95 * math.sqrt(p1 * (1 - p1) / n1 + p2 * (1 - p2) / n2)


class _Data:
    def __init__(self, rows: Sequence[Row], cfg: CampaignConfig) -> None:
        self.rows = rows
        self.cfg = cfg
        self.summary = summarize(rows, cfg)

    def has(self, *methods: str, thetas: Sequence[float] = (HIGH,)) -> bool:
        return (all(m in self.cfg.method_names for m in methods)
                and all(t in self.cfg.thetas for t in thetas))

    def cell(self, m: str, t: float, b: str = "all") -> dict[str, Any]:
        return find_cell(self.summary, m, t, b)

    def sel(self, m: str, t: float, sparse: bool | None = None) -> list[Row]:
        return [r for r in self.rows if r["method"] == m and r["theta"] == t
                and (sparse is None or (r["abundance"] < 0.15) == sparse)]


_BINS = ("<15%", "15-30%", ">=30%")


def _c1(d: _Data) -> Claim:
    text = "High visibility: both Lissajous-based methods succeed > 98 % at every abundance."
    if not d.has(LI, H_LI):
        return Claim("C1", text, "not evaluated", "", "needs lissajous, heuristic+lissajous, "
                     "theta 0.7")
    parts, fails = [], []
    for m in (LI, H_LI):
        for b in _BINS:
            c = d.cell(m, HIGH, b)
            if c["n"] == 0:
                continue
            parts.append(f"{m} {b}: {_ci(c)}")
            if not c["success_rate"] > 0.98:
                fails.append((m, b, c))
    if not fails:
        return Claim("C1", text, "holds", "; ".join(parts),
                     "Every abundance bin of both methods is above 98 %.")
    why = []
    for m, b, c in fails:
        why.append(f"{m} at {b} reaches {_p(c['success_rate'])} (truncated "
                   f"{_p(c['truncated_share'])}, out of bounds {_p(c['out_of_bounds_share'])})")
    reason = "; ".join(why) + "."
    if any(m == H_LI and c["truncated_share"] > 0 for m, _, c in fails):
        reason += (" The heuristic's failures are truncations: the paper's indefinite looping "
                   "(a centroid step on a blob smaller than the view settles on a point with "
                   "< 95 % soil and stays there). ours+lissajous removes it: "
                   + (_ci(d.cell(OURS, HIGH, SPARSE)) + " in sparse maps."
                      if d.has(OURS) else "not run."))
    naive_ok = all(d.cell(LI, HIGH, b)["success_rate"] > 0.98 for b in _BINS
                   if d.cell(LI, HIGH, b)["n"])
    verdict = "partly" if naive_ok else "does not hold"
    return Claim("C1", text, verdict, "; ".join(parts), reason)


def _c2(d: _Data) -> Claim:
    text = ("The naive expanding square fails often in sparse maps (gaps between successive "
            "scans).")
    if not d.has(ES):
        return Claim("C2", text, "not evaluated", "", "needs expanding_square")
    parts = []
    sparse_fail = math.nan
    for t in d.cfg.thetas:
        c = d.cell(ES, t, SPARSE)
        dense = d.cell(ES, t, ">=30%")
        parts.append(f"theta {t}: failure {_p(1 - c['success_rate'])} in sparse maps "
                     f"(success {_ci(c)}), {_p(1 - dense['success_rate'])} in maps >= 30 %")
        if t == HIGH or math.isnan(sparse_fail):
            sparse_fail = 1 - c["success_rate"]
    li = d.cell(LI, HIGH, SPARSE) if d.has(LI) else None
    if sparse_fail >= 0.05:
        verdict, reason = "holds", (
            f"The expanding square fails in {_p(sparse_fail)} of sparse maps.")
    else:
        verdict = "does not hold"
        trunc = d.cell(ES, HIGH, SPARSE)["truncated_share"] if d.has(ES) else math.nan
        reason = (
            f"Only {_p(sparse_fail)} of sparse maps are failures ({_p(trunc)} truncations: "
            "the square is still spiralling when the 300 actions run out, having scanned "
            "about 430 px around the start). With the waypoint spacing "
            "equal to the footprint at zh = 0 (25 px, no overlap, NOTES.md), successive scans "
            "tile the plane edge to edge: there are no gaps for a blob to hide in, and any "
            "blob that can fill a view to 95 % is eventually scanned. The expanding square "
            "pays in steps instead (it visits every cell near the start), which is what its "
            "step counts show. The paper's gaps appear only if the spacing exceeds the "
            "footprint, which it does not specify.")
        if li is not None:
            reason += f" For comparison naive Lissajous succeeds {_ci(li)} in sparse maps."
    return Claim("C2", text, verdict, "; ".join(parts), reason)


def _c3(d: _Data) -> Claim:
    text = ("The heuristic methods beat the naive patterns in steps, distance and success, "
            "most in sparse maps.")
    if not d.has(ES, LI, H_ES, H_LI):
        return Claim("C3", text, "not evaluated", "", "needs the paper's four methods")
    parts, wins, total = [], 0, 0
    gaps: dict[tuple[str, float], tuple[float, float]] = {}
    for pat in (ES, LI):
        for t in d.cfg.thetas:
            for b in ("all", SPARSE):
                n_, h_ = d.cell(pat, t, b), d.cell(f"heuristic+{pat}", t, b)
                if not n_["n"]:
                    continue
                ds = h_["success_rate"] - n_["success_rate"]
                dst = h_["mean_steps_found"] - n_["mean_steps_found"]
                dd = h_["mean_distance_found"] - n_["mean_distance_found"]
                total += 3
                wins += (ds > 0) + (dst < 0) + (dd < 0)
                parts.append(
                    f"{pat}, theta {t}, {b}: success {ds * 100:+.1f} pp, steps {dst:+.1f}, "
                    f"distance {dd:+.0f} px")
                if b == "all":
                    gaps[(pat, t)] = (ds, 0.0)
                else:
                    gaps[(pat, t)] = (gaps[(pat, t)][0], ds)
    sparse_most = all(sp <= al for al, sp in gaps.values())
    if wins == total:
        verdict = "holds"
        reason = "The heuristic wins on all three measures everywhere."
    elif wins >= total // 2:
        verdict = "partly"
        reason = (f"The heuristic wins {wins} of {total} comparisons: it is cheaper in steps "
                  "and distance when it succeeds, but its success rate is lower than the "
                  "naive patterns' because of the indefinite looping (truncations), "
                  "which is worst in sparse maps")
        reason += (" (its success gap is largest there)." if sparse_most else ".")
    else:
        verdict = "does not hold"
        reason = f"The heuristic wins only {wins} of {total} comparisons."
    if d.has(OURS, LI):
        o, n_ = d.cell(OURS, HIGH, SPARSE), d.cell(LI, HIGH, SPARSE)
        reason += (f" ours+lissajous vs lissajous, theta 0.7, sparse: success {_ci(o)} vs "
                   f"{_ci(n_)}, steps {o['mean_steps_found']:.1f} vs "
                   f"{n_['mean_steps_found']:.1f}.")
    return Claim("C3", text, verdict, "; ".join(parts), reason)


def _c4(d: _Data) -> Claim:
    text = ("In sparse maps heuristic+Lissajous travels ~80 % of the distance of "
            "heuristic+expanding square, with similar step counts.")
    if not d.has(H_ES, H_LI):
        return Claim("C4", text, "not evaluated", "", "needs both heuristic methods")
    parts, ok = [], []
    for t in d.cfg.thetas:
        li, es = d.sel(H_LI, t, True), d.sel(H_ES, t, True)
        dl, dl_h = _mean_ci(li, "distance")
        de, de_h = _mean_ci(es, "distance")
        sl, _ = _mean_ci(li, "steps")
        se, _ = _mean_ci(es, "steps")
        ratio = dl / de if de else math.nan
        # delta method for the ratio of two independent means
        r_h = ratio * math.sqrt((dl_h / dl) ** 2 + (de_h / de) ** 2) if dl and de else math.nan
        sr = sl / se if se else math.nan
        parts.append(f"theta {t}: distance ratio {ratio:.2f} ± {r_h:.2f} "
                     f"({dl:.0f} vs {de:.0f} px), steps {sl:.1f} vs {se:.1f} (ratio {sr:.2f})")
        if t == HIGH:
            ok.append(0.7 <= ratio <= 0.9)
            ok.append(0.8 <= sr <= 1.25)
    if all(ok):
        verdict, reason = "holds", ("At theta 0.7 the distance ratio is within 0.7–0.9 and "
                                    "the steps within ±20 %.")
    elif ok and ok[0]:
        verdict, reason = "partly", "The distance ratio holds; the step counts differ by > 20 %."
    elif ok and ok[1]:
        verdict, reason = "partly", ("The step counts are similar but the distance ratio is "
                                     "outside 0.7–0.9.")
    else:
        verdict, reason = "does not hold", (
            "Both differ: heuristic+Lissajous is much cheaper than heuristic+expanding square "
            "in sparse maps, in distance and in steps alike, so the paper's 'similar steps' "
            "does not hold either.")
    reason += (" Means are over successes only, so the two methods are compared on different "
               "(self-selected) sets of maps.")
    return Claim("C4", text, verdict, "; ".join(parts), reason)


def _c5(d: _Data) -> Claim:
    text = ("Low visibility costs heuristic+Lissajous ~2.6 % success and ~10 more steps in "
            "sparse maps.")
    if not d.has(H_LI, thetas=(HIGH, LOW)):
        return Claim("C5", text, "not evaluated", "", "needs heuristic+lissajous at 0.7 and 0.2")
    hi, lo = d.cell(H_LI, HIGH, SPARSE), d.cell(H_LI, LOW, SPARSE)
    drop, drop_h = _diff_ci(hi["found"], hi["n"], lo["found"], lo["n"])
    s_hi, h1 = _mean_ci(d.sel(H_LI, HIGH, True), "steps")
    s_lo, h2 = _mean_ci(d.sel(H_LI, LOW, True), "steps")
    ds, ds_h = s_lo - s_hi, math.sqrt(h1 ** 2 + h2 ** 2)
    ours = (f"success drop {drop * 100:+.1f} ± {drop_h * 100:.1f} pp ({_ci(hi)} → {_ci(lo)}); "
            f"steps {ds:+.1f} ± {ds_h:.1f} ({s_hi:.1f} → {s_lo:.1f})")
    drop_ok = drop - drop_h <= 0.026 <= drop + drop_h
    steps_ok = ds - ds_h <= 10 <= ds + ds_h
    if drop_ok and steps_ok and drop > 0 and ds > 0:
        verdict, reason = "holds", "Both intervals contain the paper's values."
    elif ds > 0 or drop > 0:
        verdict = "partly"
        steps_txt = (f"low visibility costs {ds:+.1f} steps (paper ~10"
                     + (", inside our interval)" if steps_ok else ", outside our interval)"))
        drop_txt = (f"the success drop is {drop * 100:+.1f} pp (paper 2.6"
                    + (", inside our interval)" if drop_ok else ", outside our interval)")
                    + (", consistent with no drop" if drop - drop_h <= 0 else ""))
        reason = (steps_txt[0].upper() + steps_txt[1:] + "; " + drop_txt + ". "
                  "At theta 0.2 nearly all soil is invisible above zh ≈ 0.4, so the agent "
                  "dives before it sees anything, which costs steps but not success; the "
                  "misses are the looping truncations, which happen at zh = 0 where theta "
                  "has no effect, so they are about as frequent in both visibilities.")
    else:
        verdict = "does not hold"
        reason = "Low visibility does not lower success and raise the steps here."
    return Claim("C5", text, verdict, ours, reason)


def _c6(d: _Data) -> Claim:
    text = ("Out-of-bounds failures are more common in low visibility (failure-mode figure, "
            "maps < 15 % soil).")
    if not d.has(H_ES, H_LI, thetas=(HIGH, LOW)):
        return Claim("C6", text, "not evaluated", "", "needs both heuristic methods at 0.7, 0.2")
    parts, sig_up, up = [], 0, 0
    for m in (H_ES, H_LI):
        hi, lo = d.cell(m, HIGH, SPARSE), d.cell(m, LOW, SPARSE)
        k_hi = round(hi["out_of_bounds_share"] * hi["n"])
        k_lo = round(lo["out_of_bounds_share"] * lo["n"])
        diff, h = _diff_ci(k_lo, lo["n"], k_hi, hi["n"])
        parts.append(f"{m}: out of bounds {_p(hi['out_of_bounds_share'])} (theta 0.7) → "
                     f"{_p(lo['out_of_bounds_share'])} (theta 0.2), {diff * 100:+.1f} ± "
                     f"{h * 100:.1f} pp")
        up += diff > 0
        sig_up += diff - h > 0
    if sig_up == 2:
        verdict, reason = "holds", ("Both heuristic methods leave the map more often at theta "
                                    "0.2: exploring at height with soil invisible carries "
                                    "them further before they see anything.")
    elif up:
        verdict, reason = "partly", "The share rises, but not significantly for both methods."
    else:
        verdict, reason = "does not hold", (
            "Out-of-bounds failures are not more common at theta 0.2 in this campaign"
            + (" — there are none: a centroid step lands on soil seen in the view, hence on "
               "the map, and explore steps head for the pattern's waypoints, which the "
               "heuristic never gets far enough along to leave the map before it finds soil "
               "or loops. The paper's out-of-bounds failures need a mechanism it does not "
               "describe." if up == 0 and all(
                   d.cell(m, t, SPARSE)["out_of_bounds_share"] == 0
                   for m in (H_ES, H_LI) for t in (HIGH, LOW)) else "."))
    return Claim("C6", text, verdict, "; ".join(parts), reason)


def _c7(d: _Data) -> Claim:
    text = ("The naive baselines perform the same in both visibilities (they fly at the lowest "
            "height).")
    if not d.has(ES, LI, thetas=(HIGH, LOW)):
        return Claim("C7", text, "not evaluated", "", "needs the naive methods at 0.7 and 0.2")
    parts, all_same = [], True
    for m in (ES, LI):
        a = {r["trial"]: r for r in d.sel(m, HIGH)}
        b = {r["trial"]: r for r in d.sel(m, LOW)}
        same = sum(1 for t in a if t in b and (a[t]["status"], a[t]["steps"])
                   == (b[t]["status"], b[t]["steps"]))
        parts.append(f"{m}: {_ci(d.cell(m, HIGH))} vs {_ci(d.cell(m, LOW))}; "
                     f"{same} of {len(a)} trials identical")
        all_same &= same == len(a)
    if all_same:
        verdict, reason = "holds", (
            "Identical episode by episode: with common random numbers the naive methods "
            "follow the same waypoints, and the found test happens at zh = 0 where "
            "alpha = sigmoid(0) does not depend on theta.")
    else:
        verdict, reason = "partly", "Most, not all, episodes are identical."
    return Claim("C7", text, verdict, "; ".join(parts), reason)


def evaluate_claims(rows: Sequence[Row], cfg: CampaignConfig) -> list[Claim]:
    d = _Data(rows, cfg)
    return [f(d) for f in (_c1, _c2, _c3, _c4, _c5, _c6, _c7)]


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
    for name in ("generator", "visibility", "on_sighting", "f_means", "max_steps",
                 "lissajous_ratio"):
        v = getattr(cfg, name)
        if v != getattr(default, name):
            parts.append(f"--{name.replace('_', '-')} {v}")
    return " ".join(parts)


def fidelity_markdown(rows: Sequence[Row], cfg: CampaignConfig, meta: dict[str, Any],
                      figure_dir: str) -> str:
    claims = evaluate_claims(rows, cfg)
    d = _Data(rows, cfg)
    trials = len({r["trial"] for r in rows})
    lines = [
        "# Paper fidelity",
        "",
        "<!-- Generated by `uav-soil fidelity`; do not edit by hand. -->",
        "",
        f"Generated from a campaign of **{trials} trials** ({len(rows)} episodes), root seed "
        f"{cfg.seed}, methods {', '.join(cfg.method_names)}, theta "
        f"{', '.join(str(t) for t in cfg.thetas)}, generator `{cfg.generator}`, visibility "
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
              "| method | theta | success (all) | success (< 15 %) | steps (all) | "
              "distance px (all) | truncated | out of bounds |",
              "|---|---:|---|---|---:|---:|---:|---:|"]
    for t in cfg.thetas:
        for m in cfg.method_names:
            a, s = d.cell(m, t), d.cell(m, t, SPARSE)
            lines.append(f"| {m} | {t} | {_ci(a)} | {_ci(s)} | {a['mean_steps_found']:.1f} | "
                         f"{a['mean_distance_found']:.0f} | {_p(a['truncated_share'])} | "
                         f"{_p(a['out_of_bounds_share'])} |")
    lines += ["", "## Ambiguities and the defaults chosen", "",
              "| ambiguity | default | literal reading |", "|---|---|---|"]
    for name, default, literal in AMBIGUITIES:
        lines.append(f"| {name} | {default} | {literal} |")
    lines += ["", "## Figures", ""]
    captions = {
        "visibility": "Fig. 5 stand-in: false-negative and false-positive pixel rates vs "
                      "height for both theta (the visibility model).",
        "success": "Fig. 6 stand-in: success vs soil abundance per method.",
        "steps": "Fig. 7 stand-in: mean steps of successes vs abundance.",
        "distance": "Fig. 8 stand-in: mean distance of successes vs abundance.",
        "failures": "Fig. 9 stand-in: outcomes by visibility in maps with < 15 % soil.",
        "heuristic_lissajous": "heuristic+Lissajous in both visibilities.",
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

