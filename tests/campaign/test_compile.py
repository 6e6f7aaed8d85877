"""The compiled loop's one-time compile is announced, cached, and done ahead with --warm."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from uav_soil.campaign import _compile
from uav_soil.campaign.config import CampaignConfig
from uav_soil.search import _fast

pytestmark = pytest.mark.skipif(not _fast.AVAILABLE, reason="numba is not installed")


@pytest.mark.timeout(300)
def test_cold_cache_is_announced_then_warm_runs_are_silent(tmp_path: Path) -> None:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    cmd = [sys.executable, "-m", "uav_soil.cli", "experiment", "--warm"]
    first = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert first.returncode == 0, first.stderr
    assert "compiling the campaign's episode loop once" in first.stderr
    assert "compiled and cached" in first.stderr and "could not write" not in first.stderr
    assert list((tmp_path / "numba").rglob("*.nbi")), "nothing was cached"
    second = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert second.returncode == 0, second.stderr
    assert "compiling" not in second.stderr and "already cached" in second.stderr
    # a campaign with a warm cache says nothing about compiling either
    run = subprocess.run([sys.executable, "-m", "uav_soil.cli", "experiment", "--trials", "2",
                          "--no-figures", "--out", str(tmp_path / "run")], env=env,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    per_trial = len(CampaignConfig().methods) * len(CampaignConfig().thetas)
    assert "compil" not in run.stderr and f"{2 * per_trial} episodes (2 trials)" in run.stderr


def test_warm_up_leaves_every_compiled_function_cached() -> None:
    _compile.warm_up()
    assert _compile.cache_is_warm() is True


def test_small_runs_stay_in_process_large_ones_use_the_pool() -> None:
    from uav_soil.campaign.cli import SMALL_RUN_EPISODES, _auto_workers
    from uav_soil.campaign.runner import default_workers

    assert _auto_workers(10) == 1
    assert _auto_workers(SMALL_RUN_EPISODES) == default_workers()


def test_workers_forked_from_a_fork_safe_process_give_the_same_rows() -> None:
    code = (
        "from uav_soil.campaign.runner import allow_fork, run_campaign\n"
        "from uav_soil.campaign.config import CampaignConfig\n"
        "allow_fork()\n"
        "cfg = CampaignConfig(trials=24, seed=7, max_steps=80)\n"
        "one = run_campaign(cfg, workers=1)\n"
        "two = run_campaign(cfg, workers=2, batch_size=3)\n"
        "print(len(one), one == two)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stderr
    per_trial = len(CampaignConfig().methods) * len(CampaignConfig().thetas)
    assert r.stdout.split() == [str(24 * per_trial), "True"]


def test_warm_up_stops_when_a_trial_caches_nothing_more(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stale entry that trials cannot refresh (a callee whose callers load from the cache,
    in an edited working tree) ends the warm-up after two trials, not twenty."""
    from uav_soil.campaign import runner

    calls: list[int] = []
    real = runner.run_trial
    monkeypatch.setattr(_compile, "_cache_state", lambda: (22, 23))
    monkeypatch.setattr(runner, "run_trial", lambda cfg, t, **kw: calls.append(t) or real(cfg, t))
    _compile.warm_up()
    assert calls == [0, 1]


def test_a_compiled_callers_cache_goes_stale_with_its_callees_files() -> None:
    """numba checks a cached function against its own file only; the episode loop and
    seek's call compiled code in other modules (the rules' step functions among them), so
    their stamps carry those files' hashes too (an edit there would otherwise leave the
    cached loop running the old code). The modules are found from the imports, so a rule
    the loop calls is stamped without a list to keep."""
    import hashlib
    from pathlib import Path

    from uav_soil.search import _fast, _fast_blob, _fast_draws, _fast_seek, _fast_view, seek
    from uav_soil.search._jit import compiled_callees
    from uav_soil.search.rules import _common, heuristic, naive, ours

    def digests(*modules: object) -> tuple[bytes, ...]:
        return tuple(hashlib.sha256(Path(m.__file__).read_bytes()).digest()  # type: ignore[attr-defined]
                     for m in modules)

    assert _fast.DEPENDENCIES_STAMPED and _fast_seek.DEPENDENCIES_STAMPED, \
        "numba's cache internals changed: see uav_soil/search/_jit.py"
    loop = compiled_callees(vars(_fast))
    assert set(loop) == {_fast_blob, _fast_view, _fast_draws, _common, naive, heuristic, ours}
    for name in ("_episode", "_seek_observe", "_observe_decide", "_decide"):
        stamp = getattr(_fast, name)._cache._cache_file._source_stamp
        assert stamp[1:] == digests(*loop), name
    seeks = compiled_callees(vars(_fast_seek))
    assert {_fast, seek, *loop} == set(seeks)
    stamp = _fast_seek.seek_episode._cache._cache_file._source_stamp
    assert stamp[1:] == digests(*seeks)
    # a module without compiled callees elsewhere keeps numba's own stamp
    assert not isinstance(_fast_view._cached_view._cache._cache_file._source_stamp, tuple)
