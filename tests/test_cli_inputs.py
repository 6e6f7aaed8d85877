"""Bad input, through the real commands as subprocesses: exit code 2 and one line on stderr that
names the flag or the mission field, never a traceback; an internal error has its own exit code
(70), never 1 ("not found"). Also the defaults the commands share: one seed draws one world in
``demo``, ``fly --sim`` and ``sim-vehicle``; one speed-up cap; and a not-found flight says why.

Everything here is fast (``--dry-run``, or a command that stops while checking its flags),
except one short flight of three steps.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
MISSION = REPO / "missions" / "paper-high-visibility.toml"


def _run(*argv: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PY, *argv], capture_output=True, text=True, timeout=timeout,
                          cwd=REPO, stdin=subprocess.DEVNULL)


def _one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inputs")
    rng = np.random.default_rng(0)
    not_image = d / "notes.png"
    not_image.write_text("this is not an image\n")
    # a colour photo of a field: green vegetation with brown patches and texture
    photo = np.zeros((200, 200, 3), np.uint8)
    photo[...] = (40, 140, 60)  # BGR green
    photo[60:120, 80:150] = (40, 80, 140)  # brown earth
    photo = np.clip(photo + rng.normal(0, 12, photo.shape), 0, 255).astype(np.uint8)
    colour = d / "photo.png"
    cv2.imwrite(str(colour), photo)
    grey = d / "grey.png"  # a grey photo, not a mask
    cv2.imwrite(str(grey), cv2.cvtColor(photo, cv2.COLOR_BGR2GRAY))
    binary = d / "mask.png"
    m = np.zeros((200, 200), np.uint8)
    m[60:120, 80:150] = 255
    cv2.imwrite(str(binary), m)
    files = {"not_image": not_image, "colour": colour, "grey": grey, "binary": binary}
    for name in ("not_image", "colour"):
        text = MISSION.read_text().replace("speedup = 40.0",
                                           f'speedup = 40.0\nmap = "{files[name]}"')
        assert "map = " in text
        (d / f"mission-{name}.toml").write_text(text)
        files[f"mission_{name}"] = d / f"mission-{name}.toml"
    for name, world in (("world_seed", {"seed": -1}), ("world_home", {"home": [1, "x", 3]}),
                        ("world_map", {"map": str(colour)})):
        files[name] = d / f"{name}.json"
        files[name].write_text(json.dumps(world))
    files["dir"] = d
    return files


UAV = ("-m", "uav_soil.cli")
SIM = ("-m", "sim_vehicle")
SIM_NET = ("--bind", "127.0.0.1:0", "--out", "udp:127.0.0.1:9")

# (command, arguments, the words the one error line must contain); {name} is a file above
CASES: list[tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = [
    (UAV, ("fly", "--dry-run", "--seed", "-1"), ("--seed",)),
    (UAV, ("fly", "--dry-run", "--seed", "x"), ("--seed",)),
    (UAV, ("fly", "--dry-run", "--speedup", "5000"), ("--speedup", "1000")),
    (UAV, ("fly", "--dry-run", "--speedup", "nan"), ("--speedup",)),
    (UAV, ("fly", "--dry-run", "--mission", "{mission_not_image}"), ("sim.map", "not a readable")),
    (UAV, ("fly", "--dry-run", "--mission", "{mission_colour}"), ("sim.map", "colour image")),
    (UAV, ("fly", "--dry-run", "--mission", "{not_image}"), ("not valid TOML",)),
    (UAV, ("fly", "--dry-run", "--camera", "/dev/video9"), ("--camera", "no such device")),
    (UAV, ("fly", "--dry-run", "--camera", "{dir}/none-*.png"), ("--camera", "no files")),
    (UAV, ("fly", "--dry-run", "--connect", "foo://bar"), ("--connect",)),
    (UAV, ("fly", "--dry-run", "--loss", "2"), ("--loss",)),
    (UAV, ("fly", "--dry-run", "--mqtt", "http://host"), ("--mqtt",)),
    (UAV, ("fly", "--dry-run", "--method", "zigzag"), ("--method",)),
    (UAV, ("fly", "--dry-run", "--command-timeout", "0"), ("--command-timeout",)),
    (UAV, ("fly", "--dry-run", "--no-such-flag"), ("--no-such-flag",)),
    (UAV, ("fly", "--sim", "--out", "/proc/none/run"), ("--out",)),
    (UAV, ("fly", "--sim", "--out", ""), ("--out", "empty")),  # it flew into the cwd
    (UAV, ("fly", "--dry-run", "--mission", ""), ("--mission", "empty")),
    (UAV, ("demo", "--out", ""), ("--out", "empty")),
    (UAV, ("experiment", "--out", ""), ("--out", "empty")),
    (SIM, ("--log", "", *SIM_NET), ("--log", "empty")),
    (UAV, ("demo", "--seed", "-1"), ("--seed",)),
    (UAV, ("demo", "--theta", "nan"), ("--theta",)),
    (UAV, ("demo", "--theta", "0"), ("--theta",)),
    (UAV, ("demo", "--method", "zigzag"), ("--method",)),
    (UAV, ("demo", "--map", "{not_image}"), ("--map", "not a readable")),
    (UAV, ("demo", "--map", "{colour}"), ("--map", "colour image")),
    (UAV, ("demo", "--map", "{grey}"), ("--map", "not a binary soil mask")),
    (UAV, ("demo", "--out", "/proc/none/demo"), ("--out",)),
    (UAV, ("experiment", "--trials", "1", "--only-trial", "5"), ("--only-trial",)),
    (UAV, ("experiment", "--seed", "-1"), ("--seed",)),
    (UAV, ("experiment", "--trials", "0"), ("--trials",)),
    (UAV, ("experiment", "--trials", "1", "--out", "/proc/none/x"), ("--out",)),
    (UAV, ("fidelity", "{dir}"), ("not a campaign directory",)),
    (SIM, ("--seed", "-1", *SIM_NET), ("--seed",)),
    (SIM, ("--speedup", "5000", *SIM_NET), ("--speedup",)),
    (SIM, ("--sysid", "0", *SIM_NET), ("--sysid",)),
    (SIM, ("--count", "0", *SIM_NET), ("--count",)),
    (SIM, ("--physics-hz", "0", *SIM_NET), ("--physics-hz",)),
    (SIM, ("--instance", "-1", *SIM_NET), ("--instance",)),
    (SIM, ("--loss", "1", *SIM_NET), ("--loss",)),
    (SIM, ("--http-port", "70000", *SIM_NET), ("--http-port",)),
    (SIM, ("--map", "{not_image}", *SIM_NET), ("--map", "not a readable")),
    (SIM, ("--map", "{colour}", *SIM_NET), ("--map", "colour image")),
    (SIM, ("--world-json", "{world_seed}", *SIM_NET), ("--world-json seed",)),
    (SIM, ("--world-json", "{world_home}", *SIM_NET), ("--world-json home",)),
    (SIM, ("--world-json", "{world_map}", *SIM_NET), ("--world-json map", "colour image")),
    (SIM, ("--no-such-flag",), ("--no-such-flag",)),
    (SIM, ("camera", "--follow", "udpin:127.0.0.1:0", "--seed", "-1"), ("--seed",)),
    (SIM, ("camera", "--follow", "udpin:127.0.0.1:0", "--sysid", "-1"), ("--sysid",)),
    (SIM, ("camera", "--follow", "udpin:127.0.0.1:0", "--fence-margin", "3"),
     ("--fence-margin",)),
]


@pytest.mark.parametrize(("cmd", "argv", "words"), CASES,
                         ids=[" ".join(a) for _, a, _ in CASES])
def test_bad_input_is_exit_2_and_one_line_naming_it(
        cmd: tuple[str, ...], argv: tuple[str, ...], words: tuple[str, ...],
        files: dict[str, Path], tmp_path: Path) -> None:
    args = [a.format(**files) for a in argv]
    if cmd == UAV and args[0] in ("demo", "experiment") and "--out" not in args:
        args += ["--out", str(tmp_path / "out")]
    # the timeout ends a simulator that wrongly accepted its flags and started
    r = _run(*cmd, *args, timeout=30)
    assert r.returncode == 2, (args, r.returncode, r.stderr)
    line = _one_line(r.stderr)
    if cmd == SIM:  # the simulator's errors are one JSON line
        line = json.loads(line)["error"]
    for w in words:
        assert w in line, (w, line)
    assert r.stdout == ""


def test_a_good_mask_still_loads(files: dict[str, Path], tmp_path: Path) -> None:
    r = _run(*UAV, "demo", "--map", str(files["binary"]), "--out", str(tmp_path / "o"))
    assert r.returncode in (0, 1), r.stderr
    from uav_soil.world.soilmap import load_map_png
    m = load_map_png(files["binary"])
    assert m.abundance == pytest.approx(60 * 70 / 200 ** 2)
    zero_one = tmp_path / "01.png"  # a boolean mask saved as 0/1
    cv2.imwrite(str(zero_one), (cv2.imread(str(files["binary"]), 0) > 0).astype(np.uint8))
    assert load_map_png(zero_one).abundance == m.abundance


def test_internal_error_has_its_own_exit_code() -> None:
    code = ("import sys, uav_soil.demo as d, uav_soil.cli as c\n"
            "def boom(args): raise KeyError('no such thing')\n"
            "d.run = boom\n"
            "sys.exit(c.main(['demo']))\n")
    r = _run("-c", code)
    assert r.returncode == 70, r.stderr
    line = _one_line(r.stderr)
    assert "internal error" in line and "KeyError" in line
    from uav_soil.errors import EXIT_INTERNAL
    assert EXIT_INTERNAL == 70
    helptext = _run(*UAV, "fly", "--help").stdout
    assert "70 internal error" in " ".join(helptext.split())  # the epilog
    assert "| 70 | internal error" in (REPO / "README.md").read_text()  # the exit-code table
    assert "**70** internal error" in (REPO / "docs/flying.md").read_text()


def test_internal_error_of_the_simulator_has_its_own_exit_code() -> None:
    code = ("import sys, sim_vehicle.cli as c\n"
            "def boom(args): raise KeyError('no such thing')\n"
            "c.sim_config_from_args = boom\n"
            "sys.exit(c.main([]))\n")
    r = _run("-c", code)
    assert r.returncode == 70, r.stderr
    err = json.loads(_one_line(r.stderr))["error"]
    assert "internal error" in err and "KeyError" in err


def test_internal_error_in_a_flight_is_recorded_as_70(tmp_path: Path) -> None:
    import asyncio

    from uav_soil.agent._agent import fly_mission
    from uav_soil.mission._mission import load_mission

    def broken_simulator(port: int) -> object:
        raise RuntimeError(f"a bug on port {port}")

    with pytest.raises(RuntimeError):
        asyncio.run(fly_mission(load_mission(MISSION), "udpin://127.0.0.1:0", tmp_path,
                                started_by_us=True, sim_factory=broken_simulator))  # type: ignore[arg-type]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exit_code"] == 70 and "RuntimeError" in summary["error"]


def _sim_ready(*args: str) -> dict[str, object]:
    p = subprocess.Popen([PY, "-m", "sim_vehicle", *SIM_NET, *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, cwd=REPO)
    try:
        assert p.stdout is not None
        line = p.stdout.readline()
    finally:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)
    rec = json.loads(line)
    assert rec["event"] == "ready", line
    return rec


def test_one_seed_one_world_and_one_default(tmp_path: Path) -> None:
    """demo --seed N draws the map fly --sim --seed N / sim-vehicle --seed N flies over, and
    the three default to the same seed."""
    def demo_abundance(*args: str) -> float:
        out = tmp_path / f"demo{len(args)}"
        r = _run(*UAV, "demo", *args, "--out", str(out))
        assert r.returncode in (0, 1), r.stderr
        return float(json.loads((out / "demo.json").read_text())["abundance"])

    def sim_abundance(*args: str) -> float:
        world = _sim_ready(*args)["world"]
        assert isinstance(world, dict)
        return float(world["abundance"])

    d4, s4 = demo_abundance("--seed", "4"), sim_abundance("--seed", "4")
    d_default, s_default = demo_abundance(), sim_abundance()
    assert d4 == pytest.approx(s4, abs=1e-5)
    assert d_default == pytest.approx(s_default, abs=1e-5)
    assert abs(d4 - d_default) > 1e-3  # the seeds do draw different worlds

    from uav_soil.argtypes import DEFAULT_SEED
    from uav_soil.cli import build_parser
    from uav_soil.mission._sim_world import SimWorld
    assert build_parser().parse_args(["fly"]).seed == DEFAULT_SEED
    fly_world = SimWorld.generate(DEFAULT_SEED, 1000, 0.1, None)  # what fly --sim computes
    assert fly_world.soil.abundance == pytest.approx(s_default, abs=1e-5)


def test_one_speedup_cap_and_camera_help_lists_only_what_works() -> None:
    from sim_vehicle.cli import build_camera_parser, build_parser
    from uav_soil.argtypes import SPEEDUP_MAX
    assert SPEEDUP_MAX == 1000.0
    assert build_parser().parse_args(["--speedup", "1000"]).speedup == 1000.0
    r = _run(*UAV, "fly", "--dry-run", "--speedup", "1000")
    assert r.returncode == 0, r.stderr
    assert "--fence-margin" in build_parser().format_help()
    assert "--fence-margin" not in build_camera_parser().format_help()


def test_a_flight_that_finds_nothing_says_why(tmp_path: Path) -> None:
    mission = tmp_path / "three-steps.toml"
    text = MISSION.read_text().replace("max_steps = 300", "max_steps = 3")
    assert "max_steps = 3\n" in text
    mission.write_text(text)
    out = tmp_path / "run"
    r = _run(*UAV, "fly", "--sim", "--seed", "3", "--speedup", "20", "--mission", str(mission),
             "--out", str(out), timeout=120)
    assert r.returncode == 1, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "not_found"
    why = summary["not_found_reason"]
    assert why["reason"] == "truncated" and why["steps"] == why["max_steps"] == 3
    assert 0.0 <= why["best_soil_fraction"] <= 0.95 and why["pattern_laps"] >= 0.0
    assert "in 3 steps (search.max_steps)" in why["text"]
    assert f"why          {why['text']}" in r.stdout
    end = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()][-1]
    assert end["event"] == "end" and end["reason"] == why["text"]
