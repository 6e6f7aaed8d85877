"""Start-up cost of the command line: what `uav-soil` does not import (a command imports its
own module only, its --help the same), and the env still registers whichever of uav_soil and
gymnasium is imported first."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path


def _py(code: str, cwd: Path) -> str:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, cwd=cwd)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_a_small_campaign_imports_neither_gymnasium_nor_matplotlib(tmp_path: Path) -> None:
    out = _py("import sys\nfrom uav_soil.cli import main\n"
              f"code = main(['experiment', '--trials', '2', '--no-figures', '--quiet', "
              f"'--out', {str(tmp_path / 'run')!r}])\n"
              "print(code, 'gymnasium' in sys.modules, 'matplotlib' in sys.modules)",
              tmp_path)
    assert out.split() == ["0", "False", "False"]


def test_a_small_campaign_draws_its_figures_in_other_processes(tmp_path: Path) -> None:
    """A default run this small keeps its campaign in the command, yet its figures are drawn
    in forked processes on the usable CPUs: the command never imports matplotlib."""
    from uav_soil.campaign.figures import FIGURES
    from uav_soil.campaign.runner import default_workers

    out = _py("import sys\nfrom uav_soil.cli import main\n"
              f"code = main(['experiment', '--trials', '2', '--quiet', "
              f"'--out', {str(tmp_path / 'run')!r}])\n"
              "print(code, 'matplotlib' in sys.modules)", tmp_path)
    assert out.split() == ["0", str(default_workers() == 1)]
    assert {p.name for p in (tmp_path / "run").glob("*.png")} == set(FIGURES.values())


def test_env_registers_in_either_import_order(tmp_path: Path) -> None:
    make = ("env = gym.make('uav_soil/SoilSearch-v0', theta=0.2)\n"
            "print(env.reset(seed=0)[0]['image'].shape)")
    assert _py(f"import uav_soil\nimport gymnasium as gym\n{make}", tmp_path) == "(25, 25)"
    assert _py(f"import gymnasium as gym\nimport uav_soil\n{make}", tmp_path) == "(25, 25)"
    assert _py(f"import uav_soil.env\nimport gymnasium as gym\n{make}", tmp_path) == "(25, 25)"


def _sub(parser: argparse.ArgumentParser) -> argparse._SubParsersAction:
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))


def _commands(parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    return [(c.dest, c.help or "") for c in _sub(parser)._choices_actions]


def test_the_lazy_parser_lists_what_the_modules_register() -> None:
    from uav_soil.cli import _COMMANDS, build_parser

    full = build_parser()  # every module registers its commands
    assert [n for _, cmds in _COMMANDS for n, _ in cmds] == [n for n, _ in _commands(full)]
    assert _commands(build_parser([])) == _commands(full)
    assert build_parser(["--help"]).format_help() == full.format_help()
    for name, _ in _commands(full):  # the named command complete, the same as eagerly built
        lazy = build_parser([name])
        assert _commands(lazy) == _commands(full)
        assert (_sub(lazy).choices[name].format_help()
                == _sub(full).choices[name].format_help()), name


def _imports_after(argv: list[str], tmp_path: Path) -> set[str]:
    code = ("import sys\nfrom uav_soil.cli import main\ntry:\n"
            f"    main({argv!r})\nexcept SystemExit:\n    pass\n"
            "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('numpy', 'numba', 'cv2', 'matplotlib', 'aiohttp') or m.startswith('uav_soil.'))), "
            "file=sys.stderr)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    return set(r.stderr.split())


def test_help_imports_only_the_named_command(tmp_path: Path) -> None:
    top = _imports_after(["--help"], tmp_path)
    assert not top & {"numpy", "numba", "cv2", "matplotlib", "aiohttp"}, top
    assert not {m for m in top if m.endswith(".cli") and m != "uav_soil.cli"}, top
    fly = _imports_after(["fly", "--help"], tmp_path)
    assert "uav_soil.agent.cli" in fly
    assert not fly & {"numba", "matplotlib", "aiohttp", "uav_soil.campaign.cli",
                      "uav_soil.demo"}, fly
    view = _imports_after(["view", "--help"], tmp_path)
    assert "uav_soil.web.cli" in view and "aiohttp" not in view, view
    experiment = _imports_after(["experiment", "--help"], tmp_path)
    assert "uav_soil.campaign.cli" in experiment
    assert not experiment & {"matplotlib", "aiohttp", "uav_soil.agent.cli", "uav_soil.demo",
                             "uav_soil.web.cli"}, experiment
