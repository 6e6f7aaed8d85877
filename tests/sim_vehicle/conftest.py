"""Fixtures for the sim_vehicle tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.sim_vehicle.helpers import Gcs, free_udp_port


@pytest.fixture
def gcs_port() -> int:
    return free_udp_port()


@pytest.fixture
def gcs(gcs_port: int) -> Iterator[Gcs]:
    g = Gcs(gcs_port)
    yield g
    g.close()
