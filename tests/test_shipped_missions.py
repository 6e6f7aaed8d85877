"""`uav-soil missions` and the resolution of ``--mission`` against the shipped files."""

from __future__ import annotations

from pathlib import Path

import pytest

from uav_soil.agent.cli import DEFAULT_MISSION
from uav_soil.cli import main
from uav_soil.shipped import mission_dir, resolve_mission, shipped_missions
from uav_soil.shipped import resolve_mission as _resolve_mission

REPO = Path(__file__).resolve().parents[1]


def test_shipped_missions_live_in_the_package_and_the_checkout_link_points_there() -> None:
    assert mission_dir() == REPO / "uav_soil" / "missions"
    names = {m.name for m in shipped_missions()}
    assert {"paper-high-visibility", "paper-low-visibility", "field-survey"} <= names
    link = REPO / "missions"
    assert link.is_symlink() and not Path(link.readlink()).is_absolute()
    assert link.resolve() == mission_dir()


def test_default_mission_resolves_from_the_package_whatever_the_cwd(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert _resolve_mission(DEFAULT_MISSION) == mission_dir() / "paper-high-visibility.toml"
    # the checkout-style path of the docs resolves too, and an existing local file wins
    assert resolve_mission("missions/paper-low-visibility.toml") == (
        mission_dir() / "paper-low-visibility.toml")
    local = tmp_path / "paper-low-visibility.toml"
    local.write_text("# mine\n")
    assert resolve_mission("paper-low-visibility.toml") == Path("paper-low-visibility.toml")
    assert resolve_mission("other/dir/paper-high-visibility.toml") == Path(
        "other/dir/paper-high-visibility.toml")


def test_missions_lists_and_copies_out(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["missions"]) == 0
    out = capsys.readouterr().out
    assert "paper-high-visibility" in out and "θ = 0.7" in out
    assert main(["missions", "--copy", "field-survey"]) == 0
    copy = tmp_path / "field-survey.toml"
    assert copy.read_bytes() == (mission_dir() / "field-survey.toml").read_bytes()
    # no silent overwrite; --force does; a folder takes NAME.toml
    assert main(["missions", "--copy", "field-survey"]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["missions", "--copy", "field-survey", "--force"]) == 0
    (tmp_path / "d").mkdir()
    assert main(["missions", "--copy", "paper-low-visibility", "--to", "d"]) == 0
    assert (tmp_path / "d" / "paper-low-visibility.toml").exists()


@pytest.mark.parametrize("argv, message", [
    (["missions", "--copy", "no-such"], "no shipped mission 'no-such'"),
    (["missions", "--to", "x.toml"], "go with --copy"),
    (["missions", "--copy", "field-survey", "--to", "/nonexistent/dir/x.toml"], "cannot write"),
])
def test_missions_bad_input_is_one_clear_error(argv: list[str], message: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
