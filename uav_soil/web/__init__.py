"""The mission view: a single offline page, served by the agent itself, that shows a flight
live (``uav-soil fly … --web PORT``) or replays a finished one (``uav-soil view RUN_DIR``).

See docs/web.md. Names are imported on first use (``uav-soil view --help`` does not load
aiohttp).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uav_soil._lazy import lazy_getattr

if TYPE_CHECKING:
    from uav_soil.flight._flight import Control
    from uav_soil.mission._mission import Mission
    from uav_soil.records._events import EventLog
    from uav_soil.web._http import parse_web_address
    from uav_soil.web._server import COMMANDS, WebServer
    from uav_soil.web._state import ViewState, mission_info

__all__ = ["COMMANDS", "ViewState", "WebServer", "mission_info", "parse_web_address",
           "serve_flight"]


def serve_flight(address: str, mission: Mission, events: EventLog, control: Control,
                 **kwargs: object) -> WebServer:
    """The live mission view of one flight (enter it with ``async with``)."""
    from uav_soil.web._server import WebServer
    from uav_soil.web._state import ViewState, mission_info

    return WebServer(address, ViewState(mission_info(mission)), events=events,
                     control=control, **kwargs)  # type: ignore[arg-type]


_WHERE = {"COMMANDS": "_server", "WebServer": "_server", "parse_web_address": "_http",
          "ViewState": "_state", "mission_info": "_state"}


__getattr__ = lazy_getattr(__name__, _WHERE)
