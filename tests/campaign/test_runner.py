"""Determinism, common random numbers and re-running single trials."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uav_soil.campaign import CampaignConfig, run_campaign, run_trial, trial_streams
from uav_soil.campaign.runner import batches, sort_rows
from uav_soil.campaign.summary import read_rows, write_rows
from uav_soil.errors import ConfigError
from uav_soil.search import EpisodeConfig, HeuristicConfig, MethodSpec, run_episode
from uav_soil.search.bound import search_bound
from uav_soil.world import MapConfig, VisibilityModel, generate_map
from uav_soil.world.camera import Footprint

CFG = CampaignConfig(trials=6, seed=11)


def _csv(rows: list[dict], path: Path) -> bytes:
    write_rows(path, rows)
    return path.read_bytes()


def test_same_seed_same_csv_across_worker_counts(tmp_path: Path) -> None:
    one = _csv(run_campaign(CFG, workers=1), tmp_path / "a.csv")
    two = _csv(run_campaign(CFG, workers=2, batch_size=1), tmp_path / "b.csv")
    again = _csv(run_campaign(CFG, workers=1, batch_size=4), tmp_path / "c.csv")
    assert one == two == again
    other = _csv(run_campaign(CampaignConfig(trials=6, seed=12), workers=1), tmp_path / "d.csv")
    assert other != one


def test_rows_shape_and_order() -> None:
    rows = run_campaign(CFG, workers=1)
    assert len(rows) == 6 * len(CFG.methods) * len(CFG.thetas)
    assert [r["method"] for r in rows[:6]] == list(CFG.method_names)
    assert {r["status"] for r in rows} <= {"found", "truncated", "out_of_bounds"}
    assert all(r["seed"] == f"11/{r['trial']}" for r in rows)
    for r in rows:
        assert 0 < r["steps"] <= CFG.max_steps
        if r["status"] == "truncated":
            assert r["steps"] == CFG.max_steps


def test_common_random_numbers_same_map_for_every_episode_of_a_trial() -> None:
    rows = run_trial(CFG, 2)
    assert len({(r["abundance"], r["target_abundance"], r["map_draws"]) for r in rows}) == 1
    world = generate_map(np.random.default_rng(trial_streams(11, 2).map))
    assert rows[0]["abundance"] == world.abundance
    # Different trials draw different maps.
    assert run_trial(CFG, 3)[0]["abundance"] != rows[0]["abundance"]


def test_trial_matches_run_episode_directly() -> None:
    """The campaign adds nothing to an episode: rebuilding it from the seed column with the
    public API gives the same result (so the env, which uses Episode, agrees)."""
    rows = run_trial(CFG, 4)
    s = trial_streams(11, 4)
    world = generate_map(np.random.default_rng(s.map), config=MapConfig())
    for r in rows:
        theta = r["theta"]
        res = run_episode(world, MethodSpec.parse(r["method"]),
                          config=EpisodeConfig(visibility=VisibilityModel(theta=theta)),
                          obs_rng=np.random.default_rng(s.observation),
                          policy_rng=np.random.default_rng(s.policy),
                          heuristic=HeuristicConfig(theta=theta))
        assert (res.status, res.steps, res.distance_px, res.final_x, res.final_y) == (
            r["status"], r["steps"], r["distance"], r["final_x"], r["final_y"])


def test_only_trial_reruns_one_trial_exactly() -> None:
    full = run_campaign(CFG, workers=1)
    alone = run_campaign(CampaignConfig(trials=6, seed=11, only_trials=(4,)), workers=1)
    assert alone == [r for r in full if r["trial"] == 4]


def test_streams_are_independent() -> None:
    s = trial_streams(5, 0)
    draws = [np.random.default_rng(x).random() for x in (s.map, s.observation, s.policy)]
    assert len(set(draws)) == 3
    assert trial_streams(5, 0).observation.spawn_key == s.observation.spawn_key


def test_csv_round_trip(tmp_path: Path) -> None:
    rows = run_trial(CFG, 0)
    write_rows(tmp_path / "r.csv", rows)
    assert read_rows(tmp_path / "r.csv") == rows
    unreachable = [dict(r, bound_steps=None, bound_distance=None) for r in rows]
    write_rows(tmp_path / "u.csv", unreachable)
    assert read_rows(tmp_path / "u.csv") == unreachable
    # a row without a column writes it empty; one with a column not in COLUMNS is refused
    missing = [{k: v for k, v in r.items() if k != "bound_distance"} for r in rows]
    write_rows(tmp_path / "m.csv", missing)
    assert read_rows(tmp_path / "m.csv") == [dict(r, bound_distance=None) for r in rows]
    with pytest.raises(ValueError, match="not in COLUMNS"):
        write_rows(tmp_path / "x.csv", [dict(rows[0], colour="red")])


def test_an_older_csv_without_belief_and_bound_still_reads(tmp_path: Path) -> None:
    rows = run_trial(CFG, 1)
    old = [{k: v for k, v in r.items()
            if k not in ("belief_theta", "bound_steps", "bound_distance")} for r in rows]
    path = tmp_path / "old.csv"
    path.write_text(",".join(old[0]) + "\n" + "".join(
        ",".join(str(v) for v in r.values()) + "\n" for r in old))
    back = read_rows(path)
    assert [r["belief_theta"] for r in back] == [r["theta"] for r in rows]
    assert all(r["bound_steps"] is None for r in back)


def test_every_row_carries_the_maps_bound() -> None:
    rows = run_trial(CFG, 3)
    s = trial_streams(11, 3)
    world = generate_map(np.random.default_rng(s.map), config=MapConfig())
    b = search_bound(world.mask, world.center_px, footprint=Footprint(), found_min_soil=594,
                     start_level=5)
    assert {(r["bound_steps"], r["bound_distance"]) for r in rows} == {
        (b.steps, b.distance_px)}
    found = [r for r in rows if r["status"] == "found"]
    assert found and all(r["steps"] >= 5 for r in found)


def test_belief_grid_runs_every_belief_in_every_world() -> None:
    cfg = CampaignConfig(trials=2, seed=5, methods=("seek+lissajous", "heuristic+lissajous"),
                         thetas=(0.7, 0.2), belief_thetas=(0.2, 0.7))
    rows = run_trial(cfg, 0)
    keys = [(r["theta"], r["belief_theta"], r["method"]) for r in rows]
    assert keys == [(t, b, m) for t in (0.7, 0.2) for b in (0.2, 0.7)
                    for m in ("seek+lissajous", "heuristic+lissajous")]
    # the belief is the policy's: the same world theta with the matched belief gives the
    # matched campaign's episode exactly
    matched = run_trial(CampaignConfig(trials=2, seed=5, methods=cfg.methods,
                                       thetas=(0.7, 0.2)), 0)
    diag = [r for r in rows if r["theta"] == r["belief_theta"]]
    assert [(r["status"], r["steps"], r["distance"]) for r in diag] == [
        (r["status"], r["steps"], r["distance"]) for r in matched]
    assert sort_rows(list(reversed(rows)), cfg) == rows


def test_batches_cover_every_trial_once() -> None:
    parts = batches(tuple(range(103)), workers=2)
    flat = [t for p in parts for t in p]
    assert flat == list(range(103))
    assert len(parts) > 2
    with pytest.raises(ConfigError):
        batches((1, 2), workers=1, batch_size=0)


@pytest.mark.parametrize("kw", [
    {"trials": 0}, {"thetas": (0.0,)}, {"thetas": (-0.2,)}, {"methods": ("zigzag",)},
    {"methods": ()}, {"max_steps": 0}, {"seed": -1}, {"trials": 5, "only_trials": (9,)},
    {"generator": "slow"}, {"belief_thetas": (0.0,)}, {"belief_thetas": (0.2, 0.2)},
])
def test_config_rejects_bad_values(kw: dict) -> None:
    with pytest.raises(ConfigError):
        CampaignConfig(**kw)


def test_run_campaign_rejects_bad_workers_and_backend() -> None:
    with pytest.raises(ConfigError):
        run_campaign(CFG, workers=0)
    with pytest.raises(ConfigError):
        run_campaign(CFG, backend="slurm")


def test_belief_grid_holds_the_default_campaign_bit_for_bit() -> None:
    # `make fidelity` runs one grid campaign instead of a default one and a grid one.
    plain = CampaignConfig(trials=4)
    grid = CampaignConfig(trials=4, thetas=(0.7, 0.45, 0.2), belief_thetas=(0.7, 0.45, 0.2))
    for trial in range(4):
        matched = [r for r in run_trial(grid, trial)
                   if r["belief_theta"] == r["theta"] and r["theta"] in plain.thetas]
        assert matched == run_trial(plain, trial)


def test_naive_outcome_equals_only_where_a_naive_method_cannot_tell() -> None:
    base = EpisodeConfig(visibility=VisibilityModel(theta=0.7))
    low = EpisodeConfig(visibility=VisibilityModel(theta=0.2))
    assert base.naive_outcome_equals(low) and low.naive_outcome_equals(base)
    # a found test above level 0 sees base_alpha(1), which depends on theta
    high_find = EpisodeConfig(found_max_level=1, visibility=VisibilityModel(theta=0.7))
    assert not high_find.naive_outcome_equals(
        EpisodeConfig(found_max_level=1, visibility=VisibilityModel(theta=0.2)))
    assert high_find.naive_outcome_equals(
        EpisodeConfig(found_max_level=1, visibility=VisibilityModel(theta=0.7)))
    for other in (EpisodeConfig(max_steps=299, visibility=VisibilityModel(theta=0.2)),
                  EpisodeConfig(visibility=VisibilityModel(theta=0.2, nu_sd=0.03)),
                  EpisodeConfig(visibility=VisibilityModel(theta=0.2, threshold=41)),
                  EpisodeConfig(start_level=4, visibility=VisibilityModel(theta=0.2)),
                  EpisodeConfig(footprint=Footprint(image_px=24),
                                visibility=VisibilityModel(theta=0.2))):
        assert not base.naive_outcome_equals(other), other


def test_a_naive_episode_is_the_same_under_both_paper_thetas() -> None:
    """What the campaign relies on to run a naive method once per trial for both thetas,
    checked on the plain path: each theta's own run_episode gives the same result."""
    configs = [EpisodeConfig(visibility=VisibilityModel.preset(p, t))
               for p in ("calibrated", "paper") for t in (0.7, 0.2)]
    assert configs[0].naive_outcome_equals(configs[1])
    assert configs[2].naive_outcome_equals(configs[3])
    for trial in range(6):
        s = trial_streams(5, trial)
        world = generate_map(np.random.default_rng(s.map))
        for name in ("expanding_square", "lissajous", "lawnmower"):
            res = [run_episode(world, MethodSpec.parse(name), config=c,
                               obs_rng=np.random.default_rng(s.observation),
                               policy_rng=np.random.default_rng(s.policy))
                   for c in configs]
            for a, b in ((res[0], res[1]), (res[2], res[3])):
                assert (a.status, a.steps, a.distance_px, a.final_x, a.final_y,
                        a.final_level) == (b.status, b.steps, b.distance_px, b.final_x,
                                           b.final_y, b.final_level)


def test_run_trial_runs_what_another_episode_cannot_stand_for(monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    """A naive method runs once for every theta and belief; a heuristic of another pattern
    runs unless the same kind's episode never asked its pattern for a waypoint; the rows
    stay the plain path's, which runs every episode."""
    from uav_soil.campaign import runner

    calls: list[tuple[str, float, float]] = []
    real = runner._episode

    def counting(s, world, spec, theta, heuristic, *args):  # type: ignore[no-untyped-def]
        out = real(s, world, spec, theta, heuristic, *args)
        calls.append((spec.name, theta, heuristic.theta, list(args[-1])))
        return out

    monkeypatch.setattr(runner, "_episode", counting)
    cfg = CampaignConfig(trials=40, belief_thetas=(0.2, 0.7),
                         methods=("lissajous", "expanding_square", "heuristic+lissajous",
                                  "heuristic+expanding_square", "heuristic+lawnmower",
                                  "ours+lissajous", "ours+lawnmower"))
    stood_in = 0
    for trial in range(0, 40, 4):
        calls.clear()
        rows = run_trial(cfg, trial)
        assert len(rows) == len(cfg.methods) * 2 * 2
        names = [c[0] for c in calls]
        assert names.count("lissajous") == names.count("expanding_square") == 1
        for theta in cfg.thetas:
            for belief in cfg.belief_thetas:
                for kind, patterns in (("heuristic", ("lissajous", "expanding_square",
                                                      "lawnmower")),
                                       ("ours", ("lissajous", "lawnmower"))):
                    run = [c for c in calls if c[1:3] == (theta, belief)
                           and c[0].startswith(kind + "+")]
                    assert run[0][0] == f"{kind}+{patterns[0]}"  # the first always runs
                    # after one that read no waypoint, none of the kind runs
                    first_free = next((i for i, c in enumerate(run) if c[3] == [0]), None)
                    assert len(run) == (len(patterns) if first_free is None
                                        else first_free + 1)
                    stood_in += len(patterns) - len(run)
        calls.clear()
        assert rows == run_trial(cfg, trial, use_fast=False)
        assert len(calls) == len(rows)  # the plain path runs every episode
    assert stood_in > 0  # the maps gave it something to skip
