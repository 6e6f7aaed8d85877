"""The paper's claims C1–C7 checked against a campaign's rows.

Every verdict and every sentence of the reasoning is derived from the numbers: a direction word
("fewer", "more"), "inside"/"outside" an interval, or a mechanism is only written when the data
say so (tests/campaign/test_claims.py builds tables for each case). Claims that need methods or
visibilities the campaign did not run are ``not evaluated``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.runner import Row
from uav_soil.campaign.summary import Z95, find_cell, matched_rows, summarize
from uav_soil.search.patterns import PatternConfig
from uav_soil.world.soilmap import MapConfig

__all__ = ["Claim", "evaluate_claims"]

HIGH, LOW = 0.7, 0.2
SPARSE = "<15%"
BINS = ("<15%", "15-30%", ">=30%")
ES, LI = "expanding_square", "lissajous"
H_ES, H_LI, OURS = "heuristic+expanding_square", "heuristic+lissajous", "ours+lissajous"

C1_BAR = 0.98
"""C1: 'succeed > 98 %'."""
C2_OFTEN = 0.05
"""C2: 'fails often' is read as at least 5 % of sparse maps failed."""
C4_DISTANCE = (0.7, 0.9)
"""C4: '~80 % of the distance' is read as a ratio in this band."""
C4_STEPS = (0.8, 1.25)
"""C4: 'similar step counts' is read as a ratio in this band."""
C5_DROP, C5_STEPS = 0.026, 10.0
"""C5: the paper's success drop (2.6 points) and extra steps (~10)."""


@dataclass(frozen=True)
class Claim:
    """One claim of the paper and what the campaign says about it."""

    key: str
    """C1..C7."""
    text: str
    """The claim, in the words of docs/paper-notes.md."""
    verdict: str
    """``holds``, ``partly``, ``does not hold`` or ``not evaluated``."""
    ours: str
    """Our numbers with their 95 % intervals."""
    reasoning: str
    """Why it holds or not, derived from the numbers."""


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
    if not (n1 and n2):
        return math.nan, math.nan
    p1, p2 = k1 / n1, k2 / n2
    return p1 - p2, Z95 * math.sqrt(p1 * (1 - p1) / n1 + p2 * (1 - p2) / n2)


def _inside(value: float, centre: float, half: float) -> bool:
    return centre - half <= value <= centre + half


class _Data:
    def __init__(self, rows: Sequence[Row], cfg: CampaignConfig) -> None:
        # the claims are about belief = truth; a --belief-thetas run's other rows are the
        # mismatch grid (summarize keeps them apart the same way)
        self.rows = matched_rows(rows)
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


def _not_evaluated(key: str, text: str, needs: str) -> Claim:
    return Claim(key, text, "not evaluated", "", f"needs {needs}")


def _c1(d: _Data) -> Claim:
    text = "High visibility: both Lissajous-based methods succeed > 98 % at every abundance."
    if not d.has(LI, H_LI):
        return _not_evaluated("C1", text, "lissajous, heuristic+lissajous, theta 0.7")
    parts, fails = [], []
    for m in (LI, H_LI):
        for b in BINS:
            c = d.cell(m, HIGH, b)
            if c["n"] == 0:
                continue
            parts.append(f"{m} {b}: {_ci(c)}")
            if not c["success_rate"] > C1_BAR:
                fails.append((m, b, c))
    failing = sorted({m for m, _, _ in fails}, key=(LI, H_LI).index)
    if not failing:
        return Claim("C1", text, "holds", "; ".join(parts),
                     "Every abundance bin of both methods is above 98 %.")
    verdict = "partly" if len(failing) == 1 else "does not hold"
    passing = [m for m in (LI, H_LI) if m not in failing]
    why = [f"{m} at {b} reaches {_p(c['success_rate'])} (truncated "
           f"{_p(c['truncated_share'])}, out of bounds {_p(c['out_of_bounds_share'])})"
           for m, b, c in fails]
    reason = ((f"{passing[0]} is above 98 % in every bin; " if passing else "")
              + "; ".join(why) + ".")
    trunc = sum(c["truncated_share"] * c["n"] for m, _, c in fails if m == H_LI)
    oob = sum(c["out_of_bounds_share"] * c["n"] for m, _, c in fails if m == H_LI)
    if H_LI in failing and trunc > oob:
        reason += (" Most of heuristic+lissajous's failures are truncations: the paper's "
                   "indefinite looping (a centroid step on a blob smaller than the view settles "
                   "on a point with < 95 % soil and stays there).")
        if d.has(OURS):
            o = d.cell(OURS, HIGH, SPARSE)
            above = "above" if o["success_rate"] > C1_BAR else "not above"
            reason += (f" ours+lissajous, which leaves such a blob, reaches {_ci(o)} in sparse "
                       f"maps ({above} 98 %).")
    return Claim("C1", text, verdict, "; ".join(parts), reason)


def _square_reach(d: _Data, rows: Sequence[Row]) -> float:
    """Median Chebyshev distance from the map centre of where truncated runs ended."""
    centre = MapConfig().size_px // 2
    reach = sorted(max(abs(float(r["final_x"]) - centre), abs(float(r["final_y"]) - centre))
                   for r in rows if r["status"] == "truncated")
    return reach[len(reach) // 2] if reach else math.nan


def _c2(d: _Data) -> Claim:
    text = ("The naive expanding square fails often in sparse maps (gaps between successive "
            "scans).")
    if not d.has(ES):
        return _not_evaluated("C2", text, "expanding_square")
    parts = []
    for t in d.cfg.thetas:
        c, dense = d.cell(ES, t, SPARSE), d.cell(ES, t, ">=30%")
        parts.append(f"theta {t}: failure {_p(1 - c['success_rate'])} in sparse maps "
                     f"(success {_ci(c)}), {_p(1 - dense['success_rate'])} in maps >= 30 %")
    c = d.cell(ES, HIGH, SPARSE)
    fail = 1 - c["success_rate"]
    lo_fail = 1 - c["success_ci95"][1]
    if lo_fail >= C2_OFTEN:
        verdict = "holds"
    elif fail >= C2_OFTEN:
        verdict = "partly"
    else:
        verdict = "does not hold"
    reason = (f"At theta 0.7 the expanding square fails in {_p(fail)} of sparse maps "
              f"(reading 'often' as at least {_p(C2_OFTEN)}): "
              f"{_p(c['truncated_share'])} truncated, {_p(c['out_of_bounds_share'])} out of "
              "bounds.")
    reach = _square_reach(d, d.sel(ES, HIGH, True))
    if not math.isnan(reach):
        reason += (f" A truncated square is still spiralling when the {d.cfg.max_steps} "
                   f"actions run out, about {reach:.0f} px from the start (median).")
    spacing = PatternConfig().spacing
    reason += (f" Its waypoints are {spacing:.0f} px apart, the footprint at zh = 0, so "
               "successive scans tile the plane edge to edge; the paper's gaps would need a "
               "spacing wider than the footprint, which it does not give.")
    if d.has(LI):
        reason += f" Naive Lissajous succeeds {_ci(d.cell(LI, HIGH, SPARSE))} in sparse maps."
    return Claim("C2", text, verdict, "; ".join(parts), reason)


def _c3(d: _Data) -> Claim:
    text = ("The heuristic methods beat the naive patterns in steps, distance and success, "
            "most in sparse maps.")
    if not d.has(ES, LI, H_ES, H_LI):
        return _not_evaluated("C3", text, "the paper's four methods")
    parts: list[str] = []
    wins = {"success": 0, "steps": 0, "distance": 0}
    n = 0
    better_sparse, worse_sparse, pairs = 0, 0, 0
    for pat in (ES, LI):
        for t in d.cfg.thetas:
            gap: dict[str, float] = {}
            for b in ("all", SPARSE):
                nv, hv = d.cell(pat, t, b), d.cell(f"heuristic+{pat}", t, b)
                if not nv["n"]:
                    continue
                ds = hv["success_rate"] - nv["success_rate"]
                dst = hv["mean_steps_found"] - nv["mean_steps_found"]
                dd = hv["mean_distance_found"] - nv["mean_distance_found"]
                n += 1
                wins["success"] += ds > 0
                wins["steps"] += dst < 0
                wins["distance"] += dd < 0
                gap[b] = ds
                parts.append(f"{pat}, theta {t}, {b}: success {ds * 100:+.1f} pp, steps "
                             f"{dst:+.1f}, distance {dd:+.0f} px")
            if len(gap) == 2:
                pairs += 1
                # "most in sparse maps": the success difference (heuristic - naive) is more
                # in the heuristic's favour there than over all maps
                better_sparse += gap[SPARSE] > gap["all"]
                worse_sparse += gap[SPARSE] < gap["all"]
    total = sum(wins.values())
    if total == 3 * n:
        verdict = "holds"
    elif 2 * total >= 3 * n:
        verdict = "partly"
    else:
        verdict = "does not hold"
    reason = (f"Of {n} comparisons (pattern × theta × all/sparse maps) the heuristic needs "
              f"fewer steps in {wins['steps']}, travels less in {wins['distance']} and "
              f"succeeds more often in {wins['success']} (steps and distance are means over "
              "successes).")
    reason += (f" The success difference (heuristic − naive) is more in the heuristic's favour "
               f"in sparse maps than over all maps in {better_sparse} of {pairs} cases and "
               f"less in {worse_sparse}.")
    h, nv = d.cell(H_LI, HIGH), d.cell(LI, HIGH)
    if h["truncated_share"] > nv["truncated_share"]:
        reason += (f" heuristic+lissajous ends truncated in {_p(h['truncated_share'])} of all "
                   f"maps against {_p(nv['truncated_share'])} for lissajous: the indefinite "
                   "looping.")
    if d.has(OURS):
        o, ns = d.cell(OURS, HIGH, SPARSE), d.cell(LI, HIGH, SPARSE)
        fewer = "fewer" if o["mean_steps_found"] < ns["mean_steps_found"] else "more"
        reason += (f" ours+lissajous vs lissajous, theta 0.7, sparse: success {_ci(o)} vs "
                   f"{_ci(ns)}, {fewer} steps ({o['mean_steps_found']:.1f} vs "
                   f"{ns['mean_steps_found']:.1f}).")
    return Claim("C3", text, verdict, "; ".join(parts), reason)


def _pc(v: float) -> str:
    return f"{100 * v:.0f} %"


def _band(v: float, band: tuple[float, float]) -> str:
    lo, hi = band
    return "inside" if lo <= v <= hi else ("below" if v < lo else "above")


def _c4(d: _Data) -> Claim:
    text = ("In sparse maps heuristic+Lissajous travels ~80 % of the distance of "
            "heuristic+expanding square, with similar step counts.")
    if not d.has(H_ES, H_LI):
        return _not_evaluated("C4", text, "both heuristic methods")
    parts = []
    ratios: dict[float, tuple[float, float, float]] = {}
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
        ratios[t] = (ratio, r_h, sr)
        parts.append(f"theta {t}: distance ratio {ratio:.2f} ± {r_h:.2f} "
                     f"({dl:.0f} vs {de:.0f} px), steps {sl:.1f} vs {se:.1f} (ratio {sr:.2f})")
    ratio, r_h, sr = ratios.get(HIGH, (math.nan, math.nan, math.nan))
    dist_pos, step_pos = _band(ratio, C4_DISTANCE), _band(sr, C4_STEPS)
    dist_ok, steps_ok = dist_pos == "inside", step_pos == "inside"
    verdict = ("holds" if dist_ok and steps_ok else "partly" if dist_ok or steps_ok
               else "does not hold")
    if math.isnan(ratio) or math.isnan(sr):
        return Claim("C4", text, "not evaluated", "; ".join(parts),
                     "No successes of one of the methods in sparse maps at theta 0.7.")
    lo, hi = C4_DISTANCE
    slo, shi = C4_STEPS
    less = "less" if ratio < 1 else "more"
    fewer = "fewer" if sr < 1 else "more"
    reason = (f"At theta 0.7 heuristic+Lissajous travels {_pc(ratio)} of "
              f"heuristic+expanding square's distance ({less} than it; {dist_pos} the "
              f"{_pc(lo)}–{_pc(hi)} band read as '~80 %') and takes {_pc(sr)} of its steps "
              f"({fewer}; {step_pos} the {_pc(slo)}–{_pc(shi)} band read as 'similar').")
    reason += (" Means are over successes only, so the two methods are compared on different "
               "(self-selected) sets of maps.")
    return Claim("C4", text, verdict, "; ".join(parts), reason)


def _c5(d: _Data) -> Claim:
    text = ("Low visibility costs heuristic+Lissajous ~2.6 % success and ~10 more steps in "
            "sparse maps.")
    if not d.has(H_LI, thetas=(HIGH, LOW)):
        return _not_evaluated("C5", text, "heuristic+lissajous at 0.7 and 0.2")
    hi, lo = d.cell(H_LI, HIGH, SPARSE), d.cell(H_LI, LOW, SPARSE)
    drop, drop_h = _diff_ci(hi["found"], hi["n"], lo["found"], lo["n"])
    s_hi, h1 = _mean_ci(d.sel(H_LI, HIGH, True), "steps")
    s_lo, h2 = _mean_ci(d.sel(H_LI, LOW, True), "steps")
    ds, ds_h = s_lo - s_hi, math.sqrt(h1 ** 2 + h2 ** 2)
    ours = (f"success drop {drop * 100:+.1f} ± {drop_h * 100:.1f} pp ({_ci(hi)} → {_ci(lo)}); "
            f"steps {ds:+.1f} ± {ds_h:.1f} ({s_hi:.1f} → {s_lo:.1f})")
    drop_ok = _inside(C5_DROP, drop, drop_h)
    steps_ok = _inside(C5_STEPS, ds, ds_h)
    verdict = ("holds" if drop_ok and steps_ok else "partly" if drop_ok or steps_ok
               else "does not hold")

    def where(ok: bool) -> str:
        return "inside" if ok else "outside"

    steps_word = "more" if ds > 0 else "fewer"
    reason = (f"At theta 0.2 heuristic+Lissajous takes {abs(ds):.1f} {steps_word} steps in "
              f"sparse maps (± {ds_h:.1f}; the paper's ~10 is {where(steps_ok)} our interval) "
              f"and its success {'drops' if drop > 0 else 'rises'} by "
              f"{abs(drop) * 100:.1f} pp (± {drop_h * 100:.1f}; the paper's 2.6 is "
              f"{where(drop_ok)} our interval")
    reason += ", consistent with no change)." if _inside(0.0, drop, drop_h) else ")."
    if ds - ds_h > 0:
        reason += (" The extra steps come from the blind zone: at theta 0.2 nearly all soil is "
                   "invisible above zh ≈ 0.4 (the visibility model), so the agent dives "
                   "before it sees anything.")
    if _inside(0.0, drop, drop_h) and all(
            c["truncated_share"] >= c["out_of_bounds_share"] for c in (hi, lo)):
        reason += (f" Its failures are mostly truncated episodes in about equal shares "
                   f"({_p(hi['truncated_share'])} at theta 0.7, {_p(lo['truncated_share'])} "
                   "at 0.2): the looping happens at zh = 0, where theta has no effect.")
    return Claim("C5", text, verdict, ours, reason)


def _c6(d: _Data) -> Claim:
    text = ("Out-of-bounds failures are more common in low visibility (failure-mode figure, "
            "maps < 15 % soil).")
    if not d.has(H_ES, H_LI, thetas=(HIGH, LOW)):
        return _not_evaluated("C6", text, "both heuristic methods at 0.7, 0.2")
    parts, sig_up, up, none = [], 0, 0, True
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
        none &= k_hi == 0 and k_lo == 0
    if sig_up == 2:
        verdict, reason = "holds", ("Both heuristic methods leave the map significantly more "
                                    "often at theta 0.2.")
    elif up:
        verdict = "partly"
        reason = (f"The out-of-bounds share rises at theta 0.2 for {up} of the 2 heuristic "
                  f"methods, significantly (95 %) for {sig_up}.")
    elif none:
        verdict, reason = "does not hold", (
            "No sparse-map episode of either heuristic method left the map at either "
            "visibility: a centroid step lands on soil seen in the view, hence on the map, "
            "and explore steps head for the pattern's waypoints, which lie on the map. The "
            "paper's out-of-bounds failures need a mechanism it does not describe.")
    else:
        verdict, reason = "does not hold", (
            "Out-of-bounds failures are not more common at theta 0.2 for either heuristic "
            "method.")
    return Claim("C6", text, verdict, "; ".join(parts), reason)


def _c7(d: _Data) -> Claim:
    text = ("The naive baselines perform the same in both visibilities (they fly at the lowest "
            "height).")
    if not d.has(ES, LI, thetas=(HIGH, LOW)):
        return _not_evaluated("C7", text, "the naive methods at 0.7 and 0.2")
    parts, same_all, differ = [], True, []
    for m in (ES, LI):
        a = {r["trial"]: r for r in d.sel(m, HIGH)}
        b = {r["trial"]: r for r in d.sel(m, LOW)}
        same = sum(1 for t in a if t in b and (a[t]["status"], a[t]["steps"])
                   == (b[t]["status"], b[t]["steps"]))
        hi, lo = d.cell(m, HIGH), d.cell(m, LOW)
        parts.append(f"{m}: {_ci(hi)} vs {_ci(lo)}; {same} of {len(a)} trials identical")
        same_all &= same == len(a)
        diff, h = _diff_ci(hi["found"], hi["n"], lo["found"], lo["n"])
        if not _inside(0.0, diff, h):
            differ.append(m)
    if same_all:
        verdict, reason = "holds", (
            "Identical episode by episode: with common random numbers the naive methods "
            "follow the same waypoints, and the found test happens at zh = 0 where "
            "alpha = sigmoid(0) does not depend on theta.")
    elif not differ:
        verdict, reason = "partly", ("Not every episode is identical, but no success rate "
                                     "differs significantly between the visibilities.")
    else:
        verdict, reason = "does not hold", (
            "Success differs significantly between the visibilities for "
            + ", ".join(differ) + ".")
    return Claim("C7", text, verdict, "; ".join(parts), reason)


def evaluate_claims(rows: Sequence[Row], cfg: CampaignConfig) -> list[Claim]:
    """C1–C7 in order."""
    d = _Data(rows, cfg)
    return [f(d) for f in (_c1, _c2, _c3, _c4, _c5, _c6, _c7)]
