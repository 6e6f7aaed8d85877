"""Missions: TOML files read and validated into frozen dataclasses, the field (area,
holes, band) and the world of their ``[sim]`` section. Used by ``fly``, ``plan``,
the view and the campaign.

Names are imported on first use (as :mod:`uav_soil.agent` does), so that
importing one module of the package loads no more than it needs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uav_soil._lazy import lazy_getattr

if TYPE_CHECKING:
    from uav_soil.mission._area import Area
    from uav_soil.mission._mission import (
        AltitudeBand,
        CameraSpec,
        FoundCriteria,
        Mission,
        SafetySpec,
        SearchSpec,
        SimSpec,
        SpeedSpec,
        VehicleSpec,
        load_mission,
        parse_mission,
    )
    from uav_soil.mission._sim_world import SimWorld, sim_world

__all__ = [
    "AltitudeBand",
    "Area",
    "CameraSpec",
    "FoundCriteria",
    "Mission",
    "SafetySpec",
    "SearchSpec",
    "SimSpec",
    "SimWorld",
    "SpeedSpec",
    "VehicleSpec",
    "load_mission",
    "parse_mission",
    "sim_world",
]

_WHERE = {
    "AltitudeBand": "_mission",
    "CameraSpec": "_mission",
    "FoundCriteria": "_mission",
    "Mission": "_mission",
    "SafetySpec": "_mission",
    "SearchSpec": "_mission",
    "SimSpec": "_mission",
    "SpeedSpec": "_mission",
    "VehicleSpec": "_mission",
    "load_mission": "_mission",
    "parse_mission": "_mission",
    "Area": "_area",
    "SimWorld": "_sim_world",
    "sim_world": "_sim_world",
}


__getattr__ = lazy_getattr(__name__, _WHERE)
