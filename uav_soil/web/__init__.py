"""The mission view: a single offline page, served by the agent itself, that shows a flight
live (``uav-soil fly … --web PORT``) or replays a finished one (``uav-soil view RUN_DIR``).

See docs/web.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uav_soil.web._server import COMMANDS, WebServer, parse_web_address
from uav_soil.web._state import ViewState, mission_info

if TYPE_CHECKING:
    from uav_soil.agent._agent import Control
    from uav_soil.agent._events import EventLog
    from uav_soil.agent._mission import Mission

__all__ = ["COMMANDS", "ViewState", "WebServer", "mission_info", "parse_web_address",
           "serve_flight"]


def serve_flight(address: str, mission: Mission, events: EventLog, control: Control,
                 **kwargs: object) -> WebServer:
    """The live mission view of one flight (enter it with ``async with``)."""
    return WebServer(address, ViewState(mission_info(mission)), events=events,
                     control=control, **kwargs)  # type: ignore[arg-type]
