"""The fidelity report on constructed tables: the bound and its gap, the mismatch table only
when beliefs differ from the world, belief = truth everywhere else, and the command line."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from uav_soil.campaign import figure_drawer, figures
from uav_soil.campaign.claims import evaluate_claims
from uav_soil.campaign.config import CampaignConfig
from uav_soil.campaign.fidelity import _command, bound_note, fidelity_markdown, mismatch_note
from uav_soil.campaign.runner import Row
from uav_soil.campaign.summary import summarize

METHODS = ("lissajous", "seek+lissajous")
N = 200


def _rows(cfg: CampaignConfig, bound: Any = 5, wrong_status: str = "truncated") -> list[Row]:
    """Belief = truth: every episode found in 10 steps (lissajous) or 6 (seek); a wrong
    belief: every episode ends ``wrong_status``."""
    rows: list[Row] = []
    for theta in cfg.thetas:
        for belief in cfg.belief_thetas or (theta,):
            for m in cfg.method_names:
                for i in range(N):
                    ok = belief == theta
                    steps = (10 if m == "lissajous" else 6) + (i % 3) - 1
                    rows.append({
                        "trial": i, "seed": f"0/{i}", "method": m, "theta": theta,
                        "belief_theta": belief, "abundance": 0.1 if i % 2 else 0.2,
                        "target_abundance": 0.1, "map_draws": 1,
                        "status": "found" if ok else wrong_status,
                        "steps": steps if ok else 300, "distance": 100.0 if ok else 900.0,
                        "final_x": 500.0, "final_y": 500.0, "final_level": 0,
                        "bound_steps": bound(i) if callable(bound) else bound,
                        "bound_distance": 80.0 + i})
    return rows


def _report(cfg: CampaignConfig, rows: list[Row]) -> str:
    return fidelity_markdown(rows, cfg, {}, "figures")


def _success_table(text: str) -> list[str]:
    part = text.split("## Success by method", 1)[1].split("## The full-knowledge limit")[0]
    return [ln for ln in part.splitlines() if ln.startswith("| ") and "method" not in ln]


def test_new_method_bound_and_gap_without_beliefs() -> None:
    cfg = CampaignConfig(trials=N, methods=METHODS, thetas=(0.7, 0.2))
    text = _report(cfg, _rows(cfg))
    rows = _success_table(text)
    assert len(rows) == 4 and sum("seek+lissajous" in r for r in rows) == 2
    assert "6.0 [" in text  # seek's mean steps with its interval
    assert "## The full-knowledge limit" in text
    assert "bound is **5 actions**" in text and "÷ 5" in text
    assert "start height" in text  # 5 = the levels from zh = 0.5 down to the found height
    # gap = mean steps / 5: 10 / 5 and 6 / 5
    assert "| lissajous | 0.7 | 10.0 | 5.0 | 2.00 |" in text
    assert "| seek+lissajous | 0.2 | 6.0 | 5.0 | 1.20 |" in text
    assert "Closest to the limit: seek+lissajous at theta 0.7 (1.20" in text
    assert "Wrong belief" not in text and "--belief-thetas" not in text


def test_a_varying_bound_is_not_called_constant() -> None:
    cfg = CampaignConfig(trials=N, methods=METHODS, thetas=(0.7,))
    rows = _rows(cfg, bound=lambda i: 5 + i % 2)
    note = bound_note(rows, summarize(rows, cfg))
    assert "ranges from 5 to 6 actions" in note and "÷" not in note


def test_no_bound_column_says_so() -> None:
    cfg = CampaignConfig(trials=N, methods=METHODS, thetas=(0.7,))
    rows = _rows(cfg, bound=None)
    assert "no gap" in bound_note(rows, summarize(rows, cfg))


def test_belief_grid_gets_the_mismatch_table_and_by_theta_uses_belief_equals_truth() -> None:
    cfg = CampaignConfig(trials=N, methods=METHODS, thetas=(0.7, 0.2),
                         belief_thetas=(0.7, 0.2))
    rows = _rows(cfg)
    text = _report(cfg, rows)
    # every wrong-belief episode is truncated: had they been mixed in, success would be 50 %
    for ln in _success_table(text):
        assert "100.0 %" in ln and "| 0.0 % | 0.0 % |" in ln, ln
    assert "## Wrong belief" in text
    assert "| seek+lissajous | 0.7 | 0.2 | 0.0 |" in text
    assert "| seek+lissajous | 0.2 | 0.2 | 100.0 |" in text
    assert "Lowest success with a wrong belief, per method: lissajous 0.0 %" in text
    assert "--thetas 0.7 0.2" not in _command(cfg)  # the default world thetas
    assert "--belief-thetas 0.7 0.2" in _command(cfg)
    assert f"`{_command(cfg)} --out RUN_DIR`" in text


def test_claims_ignore_the_wrong_belief_episodes() -> None:
    paper = ("expanding_square", "lissajous", "heuristic+expanding_square",
             "heuristic+lissajous", "ours+lissajous", "seek+lissajous")
    plain = CampaignConfig(trials=N, methods=paper, thetas=(0.7, 0.2))
    grid = CampaignConfig(trials=N, methods=paper, thetas=(0.7, 0.2), belief_thetas=(0.7, 0.2))
    assert evaluate_claims(_rows(plain), plain) == evaluate_claims(_rows(grid), grid)


def test_mismatch_note_picks_the_worst_wrong_belief() -> None:
    cfg = CampaignConfig(trials=N, methods=METHODS, thetas=(0.7, 0.2),
                         belief_thetas=(0.7, 0.2))
    rows = _rows(cfg, wrong_status="found")
    for r in rows:  # lissajous fails half its maps when it believes 0.2 in a 0.7 world
        if (r["method"], r["belief_theta"], r["theta"]) == ("lissajous", 0.2, 0.7) \
                and r["trial"] % 2:
            r["status"] = "truncated"
    note = mismatch_note(summarize(rows, cfg))
    assert "lissajous 50.0 %" in note and "(belief 0.2, world 0.7)" in note
    assert "seek+lissajous 100.0 % [" in note
    assert "(the same in every cell, right belief included)" in note  # seek: all found
    assert note.count("the same in every cell") == 1  # not lissajous


def test_command_reproduces_world_and_belief_thetas() -> None:
    cfg = CampaignConfig(trials=5000, thetas=(0.7, 0.45, 0.2), belief_thetas=(0.7, 0.45, 0.2))
    assert _command(cfg) == ("uav-soil experiment --trials 5000 --seed 0 --thetas 0.7 0.45 0.2 "
                             "--belief-thetas 0.7 0.45 0.2")


def test_figures_draw_belief_equals_truth_only(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = CampaignConfig(trials=N, methods=METHODS, thetas=(0.7, 0.2),
                         belief_thetas=(0.7, 0.2))
    seen: list[list[Row]] = []

    def capture(rows: list[Row], *_: Any, **__: Any) -> None:
        seen.append(list(rows))

    for name in ("_vs_abundance", "_failures", "_heuristic_lissajous"):
        monkeypatch.setattr(figures, name, capture)
    monkeypatch.setattr(figures, "_visibility", lambda *_: None)
    figure_drawer.write_figures(tmp_path, _rows(cfg), cfg)
    assert len(seen) == 5
    for rows in seen:
        assert rows and all(r["belief_theta"] == r["theta"] for r in rows)
        assert len(rows) == N * len(METHODS) * len(cfg.thetas)


def test_visibility_words_follow_the_thetas_run() -> None:
    assert figures._visibility_word(0.7, (0.7, 0.2)) == " (high visibility)"
    assert figures._visibility_word(0.45, (0.7, 0.45, 0.2)) == " (intermediate visibility)"
    assert figures._visibility_word(0.2, (0.7, 0.45, 0.2)) == " (low visibility)"
    assert figures._visibility_word(0.45, (0.45,)) == ""
    assert figures._each((0.7, 0.2)) == "both visibilities"
    assert figures._each((0.7, 0.45, 0.2)) == "each visibility"
    assert figures._each((0.45,)) == "θ = 0.45"
