"""``[sampling]`` in missions and the simulated world sized to the field."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.field.conftest import FIELDS, REPO
from uav_soil.agent._sim import SimProcess
from uav_soil.errors import ConfigError, MissionError
from uav_soil.field.world import world_size_px
from uav_soil.mission._mission import load_mission

MISSIONS = FIELDS.parent


def _with(tmp_path: Path, old: str, new: str, src: str = "grid-sampling.toml") -> Path:
    text = (MISSIONS / src).read_text()
    assert old in text
    text = text.replace(old, new).replace('"fields/', f'"{FIELDS}/')
    p = tmp_path / "m.toml"
    p.write_text(text)
    return p


def test_shipped_sampling_missions_load() -> None:
    g = load_mission(MISSIONS / "grid-sampling.toml")
    assert g.sampling.scheme == "grid" and g.sampling.cell_m == 100.0
    assert g.sampling.max_steps_per_sample == 25 and len(g.area.holes_ne) == 1
    z = load_mission(MISSIONS / "zone-sampling.toml")
    assert z.sampling.scheme == "zones" and z.sampling.count == 5
    assert z.area.boundary_path.endswith(".kml")
    assert z.area.shape.polygon.symmetric_difference(g.area.shape.polygon).area < 0.01
    # a mission without [sampling] is today's single search
    assert load_mission(REPO / "missions" / "field-survey.toml").sampling.scheme == "single"


@pytest.mark.parametrize(("old", "new", "where", "text"), [
    ('scheme = "grid"', 'scheme = "hex"', "sampling.scheme", "must be one of"),
    ("cell_m = 100.0", "cell_m = 0.5", "sampling.cell_m", ">= 1.0"),
    ("min_cell_fraction = 0.3", "min_cell_fraction = 1.5", "sampling.min_cell_fraction", "<="),
    ('small_cells = "merge"', 'small_cells = "drop"', "sampling.small_cells", "must be one of"),
    ("max_steps_per_sample = 25", "max_steps_per_sample = 0", "sampling.max_steps_per_sample",
     ">= 1"),
    ('scheme = "grid"', 'scheme = "grid"\ncount = 4', "sampling.count", "only applies"),
    ('scheme = "grid"', 'scheme = "grid"\ncolour = 4', "sampling.colour", "unknown key"),
    ("resolution_m_px = 0.25", "resolution_m_px = 0.01", "sim.resolution_m_px",
     "at most 20000 px"),
])
def test_bad_sampling_values_name_the_field(tmp_path: Path, old: str, new: str, where: str,
                                            text: str) -> None:
    with pytest.raises(MissionError) as ei:
        load_mission(_with(tmp_path, old, new))
    assert ei.value.field == where and text in str(ei.value)


def test_world_size_covers_the_field_plus_margin() -> None:
    assert world_size_px((-140.0, 160.0, -200.0, 200.0), 0.25) == 2 * 880 + 1
    assert world_size_px((-1.0, 1.0, -1.0, 1.0), 0.5, margin_m=0.0, at_least_px=800) == 800
    with pytest.raises(ConfigError, match="resolution_m_px >= "):
        world_size_px((-5000.0, 5000.0, -10.0, 10.0), 0.1)


def test_sim_world_is_sized_to_a_boundary_field() -> None:
    m = load_mission(MISSIONS / "grid-sampling.toml")
    sim = SimProcess(m, out_port=1, seed=3, speedup=10.0)
    argv = sim.argv()
    side = int(argv[argv.index("--map-size") + 1])
    n0, n1, e0, e1 = m.area.shape.bounds_ne
    reach_px = max(abs(n0), n1, abs(e0), e1) / m.sim.resolution_m_px
    assert side > 2 * reach_px and side > m.sim.size_px
    world = sim.world()
    assert world.soil.width_px == side  # the agent's copy of the world matches
    for n, e in [(n0, e0), (n1, e1), (n0, e1), (n1, e0)]:
        x, y = world.to_px(n, e)
        assert world.soil.contains(x, y)
    # box missions keep the size they give
    box = load_mission(REPO / "missions" / "paper-high-visibility.toml")
    assert SimProcess(box, out_port=1, seed=3, speedup=10.0).map_size_px() == box.sim.size_px
