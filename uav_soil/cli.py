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

# Each module defines register(subparsers); its parser sets ``func(args) -> int``.
_COMMANDS = (
    "uav_soil.demo",
    "uav_soil.campaign.cli",
    "uav_soil.agent.cli",
    "uav_soil.plan",
    "uav_soil.web.cli",
    "uav_soil.shipped",
)


class OneLineParser(argparse.ArgumentParser):
    """argparse with a one-line error (``PROG: error: argument --seed: ...``), exit 2.

    argparse's default prints the whole usage first, several wrapped lines for ``fly``;
    subparsers inherit this class.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="uav-soil",
        description="Soil-sample search by drone: the paper's heuristic, its Monte Carlo "
        "campaign, and a MAVLink mission agent.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in _COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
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
