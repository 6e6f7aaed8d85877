"""The ``uav-soil`` command: one parser, each subcommand registered by the module that owns it.

Exit codes: 0 success (found), 1 not found, 2 bad input, 3 vehicle or link failure, 4 pilot
override, 70 internal error (a bug), 130 interrupted. Bad input is always one line on stderr
naming the flag or field; an unexpected exception is one line too (its traceback with
``UAV_SOIL_TRACEBACK=1``).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
from collections.abc import Sequence
from typing import NoReturn

from uav_soil.errors import (
    EXIT_INTERNAL,
    ConfigError,
    MapError,
    PilotOverrideError,
    UavSoilError,
    VehicleError,
)

__all__ = ["OneLineParser", "main"]

# Each module defines register(subparsers); its parsers set ``func(args) -> int``. Next to
# each module, the commands it registers and their one-line help, so that ``uav-soil --help``
# and a run of one command import no other command's module (tests/test_startup.py checks
# that these match what the modules register).
_COMMANDS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("uav_soil.demo", (("demo", "run one search episode and draw it over its map"),)),
    ("uav_soil.campaign.cli", (
        ("experiment", "run the paper's Monte Carlo campaign"),
        ("fidelity", "write the paper-fidelity report from a campaign directory"))),
    ("uav_soil.agent.cli", (
        ("fly", "fly the soil search over MAVLink (simulator, SITL or a real autopilot)"),)),
    ("uav_soil.plan", (
        ("plan", "write a mission's sampling plan for review (QGroundControl, KML, ...)"),)),
    ("uav_soil.web.cli", (
        ("view", "replay a finished flight (a fly --out folder) in the browser"),)),
    ("uav_soil.shipped", (
        ("missions", "list the shipped mission files, or copy one out to edit"),)),
)


class OneLineParser(argparse.ArgumentParser):
    """argparse with a one-line error (``PROG: error: argument --seed: ...``), exit 2.

    argparse's default prints the whole usage first, several wrapped lines for ``fly``;
    subparsers inherit this class.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _command_module(argv: Sequence[str]) -> str | None:
    """The module registering the command named in ``argv`` (its first word that is not an
    option); None for no or an unknown command."""
    word = next((a for a in argv if not a.startswith("-")), None)
    return next((module for module, cmds in _COMMANDS if any(n == word for n, _ in cmds)),
                None)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The command line's parser. Without ``argv`` every command is complete; with it only
    the module of the command ``argv`` names is imported, and the other commands are
    placeholders carrying their help line (all ``uav-soil --help`` shows of them)."""
    parser = OneLineParser(
        prog="uav-soil",
        description="Soil-sample search by drone: the paper's heuristic, its Monte Carlo "
        "campaign, and a MAVLink mission agent.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = None if argv is None else _command_module(argv)
    for module, commands in _COMMANDS:
        if argv is None or module == chosen:
            importlib.import_module(module).register(sub)
        else:
            for name, help_line in commands:
                sub.add_parser(name, help=help_line)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    try:
        args = build_parser(argv).parse_args(argv)  # imports the command's module
    except KeyboardInterrupt:
        print("uav-soil: interrupted", file=sys.stderr)
        return 130
    try:
        code = int(args.func(args))
    except KeyboardInterrupt:
        print("uav-soil: interrupted", file=sys.stderr)
        return 130
    except (ConfigError, MapError) as exc:
        print(f"uav-soil: error: {exc}", file=sys.stderr)
        return 2
    except VehicleError as exc:
        print(f"uav-soil: vehicle error: {exc}", file=sys.stderr)
        return 3
    except PilotOverrideError as exc:
        print(f"uav-soil: pilot override: {exc}", file=sys.stderr)
        return 4
    except UavSoilError as exc:
        print(f"uav-soil: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug: never exit 1, which means "not found"
        if os.environ.get("UAV_SOIL_TRACEBACK"):
            traceback.print_exc()
        print(f"uav-soil: internal error (exit {EXIT_INTERNAL}, a bug): "
              f"{type(exc).__name__}: {exc}; UAV_SOIL_TRACEBACK=1 shows the traceback",
              file=sys.stderr)
        return EXIT_INTERNAL
    return code


if __name__ == "__main__":
    sys.exit(main())
