"""A small campaign shared by the campaign tests (one CLI run, figures included)."""

from __future__ import annotations

from pathlib import Path

import pytest

from uav_soil.cli import main


@pytest.fixture(scope="session")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("campaign") / "run"
    code = main(["experiment", "--trials", "16", "--seed", "3", "--workers", "1", "--quiet",
                 "--out", str(out)])
    assert code == 0
    return out
