"""The world: soil maps, the camera footprint, what the camera sees and how visibility hides it.

Pure code: no network, no global state, every random draw from a ``numpy.random.Generator``.
"""

from uav_soil.world.camera import LEVELS, CameraModel, Footprint, level_to_zh, zh_to_level
from uav_soil.world.soilmap import MapConfig, SoilMap, generate_map, load_map_png
from uav_soil.world.view import image_to_map_offset, map_to_image_offset, render_view
from uav_soil.world.visibility import VisibilityModel, sigmoid

__all__ = [
    "LEVELS",
    "CameraModel",
    "Footprint",
    "MapConfig",
    "SoilMap",
    "VisibilityModel",
    "generate_map",
    "image_to_map_offset",
    "level_to_zh",
    "load_map_png",
    "map_to_image_offset",
    "render_view",
    "sigmoid",
    "zh_to_level",
]
