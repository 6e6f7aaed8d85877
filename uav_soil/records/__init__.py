"""What a flight leaves behind: events.jsonl, track.csv, the images and their poses,
the mission copy, trajectory.png, each writer with its reader beside it.

Names are imported on first use (as :mod:`uav_soil.agent` does), so that
importing one module of the package loads no more than it needs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uav_soil._lazy import lazy_getattr

if TYPE_CHECKING:
    from uav_soil.records._events import (
        EventLog,
        ImageArchive,
        TrackWriter,
        read_events,
        read_poses,
        read_track,
    )

__all__ = [
    "EventLog",
    "ImageArchive",
    "TrackWriter",
    "read_events",
    "read_poses",
    "read_track",
]

_WHERE = {
    "EventLog": "_events",
    "ImageArchive": "_events",
    "TrackWriter": "_events",
    "read_events": "_events",
    "read_poses": "_events",
    "read_track": "_events",
}


__getattr__ = lazy_getattr(__name__, _WHERE)
