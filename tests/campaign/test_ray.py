"""The Ray backend, for real, on a local Ray (skipped when Ray is not installed)."""

from __future__ import annotations

import pytest

from uav_soil.campaign import CampaignConfig, run_campaign

ray = pytest.importorskip("ray")


@pytest.mark.timeout(170)
def test_ray_backend_matches_local() -> None:
    cfg = CampaignConfig(trials=4, seed=21, methods=("lissajous", "heuristic+lissajous"))
    local = run_campaign(cfg, workers=1)
    done: list[int] = []
    remote = run_campaign(cfg, workers=2, backend="ray", batch_size=1, progress=done.append)
    assert remote == local
    assert sum(done) == 4
    assert not ray.is_initialized()  # the local Ray we started is shut down
