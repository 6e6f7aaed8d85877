"""The mission's ``[sim]`` field-effect keys (issue 21): ``realism`` and the single effects
reach sim-vehicle as its flags; bad values are one clear error naming the key; fly --sim
paces its simulator (``--lockstep``)."""

from __future__ import annotations

import tomllib

import pytest

from tests.agent.conftest import MISSIONS
from uav_soil.agent import parse_mission
from uav_soil.agent._sim import SimProcess
from uav_soil.errors import ConfigError

PAPER = MISSIONS / "paper-high-visibility.toml"


def _mission(**sim: object):  # type: ignore[no-untyped-def]
    data = tomllib.loads(PAPER.read_text())
    data["sim"].update(sim)
    return parse_mission(data, str(PAPER))


def _argv(**sim: object) -> list[str]:
    return SimProcess(_mission(**sim), out_port=14999, seed=3, speedup=40.0).argv()


def test_off_by_default_and_paced() -> None:
    argv = _argv()
    assert "--lockstep" in argv
    assert not any(a.startswith(("--realism", "--gps", "--wind", "--gust", "--capture"))
                   for a in argv)


def test_the_preset_and_single_effects_become_flags() -> None:
    argv = _argv(realism="field", gps_noise_m=0.5, wind_m_s=3, capture_latency_ms=80.0)
    assert argv[argv.index("--realism") + 1] == "field"
    assert float(argv[argv.index("--gps-noise") + 1]) == 0.5
    assert float(argv[argv.index("--wind") + 1]) == 3.0
    assert float(argv[argv.index("--capture-latency-ms") + 1]) == 80.0


def test_the_flags_are_sim_vehicles_own() -> None:
    from sim_vehicle.cli import build_parser, sim_config_from_args

    argv = _argv(realism="field", gps_noise_m=0.5)
    i = argv.index("sim_vehicle")
    cfg = sim_config_from_args(build_parser().parse_args(argv[i + 1:]))
    r = cfg.vehicle.realism
    assert cfg.vehicle.lockstep is True
    assert r.gps_noise_m == 0.5 and r.wind_m_s == 5.0 and r.gust_m_s == 8.0  # preset + key
    assert r.capture_latency_ms == 50.0


@pytest.mark.parametrize(("key", "value"), [("realism", "storm"), ("gps_noise_m", -1.0),
                                            ("wind_m_s", 100.0), ("gust_m_s", "strong")])
def test_bad_values_name_the_key(key: str, value: object) -> None:
    with pytest.raises(ConfigError, match=f"sim.{key}"):
        _mission(**{key: value})
