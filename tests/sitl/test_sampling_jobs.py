"""A two-cell grid sampling job on real autopilots (``make sitl-test``): land on each sample and
take off again (issue 19: on both the job ended at the first sample).

ArduCopter SITL (``ARDUCOPTER_SITL``) and PX4 SIH (``PX4_SIH_BUILD``) each fly the job of
:func:`tests.sitl.conftest.sampling_field` (two 40 m cells, a soil disc in each) with the
follower camera rendering that map at the autopilot's pose. The job must sample both cells,
landing on each, with no takeover seen: the autopilot's own disarm on the ground (and PX4's
return to OFFBOARD while disarmed) is the end of the agent's landing, and the take-off after a
sample climbs (ArduCopter drops a GUIDED take-off for a position target that arrives while it
is still landed, so no target streams until the vehicle is airborne).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.sitl.conftest import (
    ArduCopter,
    Px4,
    agent,
    events,
    finish,
    follower,
    sampling_field,
)

JOB_TIMEOUT_S = 1200.0  # real time: two cells of at most 25 steps, two landings

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(JOB_TIMEOUT_S + 300)]


def _fly_two_cells(tmp_path: Path, autopilot: str) -> list[str]:
    """Fly the job; returns the autopilot's texts the agent recorded."""
    mission, world = sampling_field(tmp_path)
    out = tmp_path / "run"
    with follower(1, tmp_path, world=world) as ready:
        assert ready["home"] == "autopilot"
        code, stdout, stderr = finish(agent(out, mission=mission), JOB_TIMEOUT_S)
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0 and summary["status"] == "sampled", (stdout + stderr)[-3000:]
    assert summary["autopilot"] == autopilot
    smp = summary["sampling"]
    assert smp["cells"] == 2 and smp["sampled"] == 2, smp
    ev = events(out)
    assert not any(e.get("event") == "override" for e in ev)
    assert sum(e.get("event") == "landed_to_sample" for e in ev) == 2
    # after each landing: the stream paused, armed, took off, streaming again once airborne
    assert sum(e.get("event") == "stream_paused" for e in ev) == 2
    assert [e["mode"] for e in ev if e.get("event") == "mode_set"][-1] == "rtl"
    return [str(e["text"]) for e in ev if e.get("event") == "statustext"]


def test_two_cell_sampling_job_on_arducopter_sitl(arducopter: ArduCopter,
                                                  tmp_path: Path) -> None:
    texts = _fly_two_cells(tmp_path, "ardupilot")
    assert texts.count("Disarming motors") >= 2, texts  # LAND's disarm on each sample


def test_two_cell_sampling_job_on_px4_sih(px4: Px4, tmp_path: Path) -> None:
    texts = _fly_two_cells(tmp_path, "px4")
    assert texts.count("Disarmed by landing") >= 2, texts
