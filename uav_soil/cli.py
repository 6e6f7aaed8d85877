"""The ``uav-soil`` command: one parser, each subcommand registered by the module that owns it.

Exit codes: 0 success (found), 1 not found, 2 bad input, 3 vehicle or link failure, 4 pilot
override, 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from uav_soil.errors import ConfigError, MapError, PilotOverrideError, UavSoilError, VehicleError

__all__ = ["main"]

# Each module defines register(subparsers); its parser sets ``func(args) -> int``.
_COMMANDS = (
    "uav_soil.demo",
    "uav_soil.campaign.cli",
    "uav_soil.agent.cli",
    "uav_soil.shipped",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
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
    return code


if __name__ == "__main__":
    sys.exit(main())
