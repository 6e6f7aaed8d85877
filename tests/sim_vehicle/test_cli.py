"""The command line: help, flag parsing, the ready line, errors, world JSON."""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import pytest

from sim_vehicle.cli import build_camera_parser, build_parser, sim_config_from_args
from sim_vehicle.errors import ConfigError
from sim_vehicle.px4 import DEFAULT_QUIRKS
from tests.sim_vehicle.helpers import PYTHON, REPO, Gcs, SimProcess, free_udp_port


@pytest.mark.parametrize("parser", [build_parser(), build_camera_parser()])
def test_every_flag_is_documented(parser: argparse.ArgumentParser) -> None:
    text = parser.format_help()
    for action in parser._actions:
        assert action.help and action.help != argparse.SUPPRESS, action.option_strings
        for opt in action.option_strings:
            assert opt in text


def test_instance_offsets_ports_and_sysid() -> None:
    cfg = sim_config_from_args(build_parser().parse_args(["--instance", "2", "--count", "2"]))
    assert cfg.vehicle.sysid == 3 and cfg.link.bind == ("127.0.0.1", 18572)
    assert cfg.link.outs == (("127.0.0.1", 14542), ("127.0.0.1", 14552))
    second = cfg.link_config(1)
    assert second.outs == (("127.0.0.1", 14543), ("127.0.0.1", 14553))
    assert cfg.vehicle_config(1).sysid == 4


def test_world_json_and_flags_override(tmp_path: Path) -> None:
    p = tmp_path / "w.json"
    p.write_text(json.dumps({"seed": 9, "abundance": 0.3, "resolution_m_px": 0.2,
                             "visibility_theta": 0.2, "home": [10.0, 20.0, 30.0]}))
    args = build_parser().parse_args(["--world-json", str(p), "--abundance", "0.1"])
    w = sim_config_from_args(args).world
    assert (w.seed, w.abundance, w.resolution_m_px, w.visibility_theta) == (9, 0.1, 0.2, 0.2)
    assert (w.home_lat_deg, w.home_lon_deg, w.home_alt_m) == (10.0, 20.0, 30.0)
    p.write_text(json.dumps({"colour": "blue"}))
    with pytest.raises(ConfigError):
        sim_config_from_args(build_parser().parse_args(["--world-json", str(p)]))


def test_bad_values_fail_with_one_json_error_line() -> None:
    r = subprocess.run([PYTHON, "-m", "sim_vehicle", "--abundance", "1.5", "--bind",
                        "127.0.0.1:0", "--out", "udp:127.0.0.1:9"], capture_output=True,
                       text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and r.stdout == ""
    err = json.loads(r.stderr.strip().splitlines()[-1])
    assert err["event"] == "error" and "abundance" in err["error"]
    r = subprocess.run([PYTHON, "-m", "sim_vehicle", "--signing-key", "abcd"],
                       capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and "32 bytes" in r.stderr


def test_px4_quirks_flag() -> None:
    def quirks(*argv: str) -> frozenset[str]:
        return sim_config_from_args(build_parser().parse_args(list(argv))).vehicle.quirks
    assert quirks() == DEFAULT_QUIRKS == {"home-drift"}  # what every PX4 SIH flight does
    assert quirks("--px4-quirks", "all") == {"home-drift", "manual-mode", "duplicate-camera",
                                             "double-ack"}
    assert quirks("--px4-quirks", "home-drift", "--duplicate-camera") == {
        "home-drift", "duplicate-camera"}
    assert quirks("--px4-quirks", "none") == frozenset()
    r = subprocess.run([PYTHON, "-m", "sim_vehicle", "--px4-quirks", "home-drift,bogus"],
                       capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "bogus" in json.loads(err[0])["error"]


def test_ready_line_lists_every_vehicle_and_stops_on_sigterm() -> None:
    sim = SimProcess(["--count", "2", "--bind", "127.0.0.1:0", "--out", "udp:127.0.0.1:9",
                      "--speedup", "5", "--map-size", "300", "--autopilot", "ardupilot"])
    try:
        r = sim.ready
        assert r["event"] == "ready" and r["autopilot"] == "ardupilot"
        assert [v["sysid"] for v in r["vehicles"]] == [1, 2]
        assert r["vehicles"][1]["out"] == ["127.0.0.1:10"]
        assert all(v["camera_url"].startswith("http://127.0.0.1:") for v in r["vehicles"])
        assert r["world"]["width_px"] == 300
    finally:
        assert sim.stop(15) == 0
    stopped = json.loads(sim.next_line(5.0) or "{}")
    assert stopped["event"] == "stopped" and len(stopped["vehicles"]) == 2


def test_camera_follower_cli_starts_and_heartbeats(gcs: Gcs, gcs_port: int) -> None:
    follow = free_udp_port()
    sim = SimProcess(["camera", "--follow", f"udpin:127.0.0.1:{follow}", "--out",
                      f"udp:127.0.0.1:{gcs_port}", "--map-size", "300", "--sysid", "3"])
    try:
        r = sim.ready
        assert r["event"] == "ready" and r["mode"] == "camera-follow" and r["sysid"] == 3
        assert r["follow"] == f"127.0.0.1:{follow}"
        hb = gcs.recv("HEARTBEAT", 5.0, src_comp=100)
        assert hb is not None and hb.get_srcSystem() == 3 and hb.type == 30
        # No autopilot pose yet: a capture is refused for now, not faked.
        ack = gcs.command(2000, 0, 0, 1, 1, comp=100, sysid=3)
        assert ack is not None and ack.result == 1  # MAV_RESULT_TEMPORARILY_REJECTED
    finally:
        assert sim.stop(2) == 0
    stopped = json.loads(sim.next_line(5.0) or "{}")
    assert stopped == {"event": "stopped", "images": 0, "has_pose": False, "home": [
        47.397742, 8.545594, 488.0], "home_from_autopilot": True, "home_updates": 0}
