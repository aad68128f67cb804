"""The map both nodes read: ``map`` (nav_msgs/OccupancyGrid) or ``map_image`` (sensor_msgs/Image
with map_server's thresholds as parameters).

One set of parameters and one conversion for the planner and the meta-reasoner, so the
normaliser predicts the optimum on the same workspace the planner plans on, whichever topic
brought it (before, the meta-reasoner read only ``map`` and fell back to the straight line for
a robot that sent images). The shipped params file gives these in its shared ``/**`` section.
"""
from __future__ import annotations

import math

from rcl_interfaces.msg import FloatingPointRange, IntegerRange

from . import conversions as conv
from . import protocol as proto

MAP_MODES = ("trinary", "scale", "raw")


def float_range(lo, hi):
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


def int_range(lo, hi):
    return [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]


# name -> (default, description, extra descriptor fields), as the nodes' PARAMETERS.
MAP_PARAMETERS = {
    "frame_id": ("map", "frame of maps, requests and paths (a map in another frame is "
                 "rejected)", {"read_only": True}),
    "unknown_is_occupied": (True, "treat unknown map cells (-1) as obstacles", {}),
    "map_image.resolution": (0.05, "metres per pixel of images on map_image",
                             {"floating_point_range": float_range(1e-6, 1e6)}),
    "map_image.origin": ([0.0, 0.0, 0.0], "[x, y, yaw] of the image's lower-left pixel corner "
                         "(yaw must be 0)", {}),
    "map_image.negate": (0, "map_server's negate", {"integer_range": int_range(0, 1)}),
    "map_image.occupied_thresh": (0.65, "map_server's occupied_thresh",
                                  {"floating_point_range": float_range(0.0, 1.0)}),
    "map_image.free_thresh": (0.196, "map_server's free_thresh",
                              {"floating_point_range": float_range(0.0, 1.0)}),
    "map_image.mode": ("trinary", "map_server's mode",
                       {"additional_constraints": "trinary, scale or raw"}),
}


def validate_map_values(values: dict) -> str | None:
    """The reason the map parameters among ``values`` are invalid, or None."""
    if not values["frame_id"]:
        return "frame_id: must not be empty"
    if values["map_image.mode"] not in MAP_MODES:
        return f"map_image.mode: must be trinary, scale or raw, got {values['map_image.mode']!r}"
    if values["map_image.free_thresh"] > values["map_image.occupied_thresh"]:
        return "map_image.free_thresh must not exceed map_image.occupied_thresh"
    origin = values["map_image.origin"]
    if len(origin) != 3 or not all(math.isfinite(v) for v in origin) or abs(origin[2]) > 1e-9:
        return f"map_image.origin: expected finite [x, y, 0.0], got {list(origin)}"
    return None


def _check_frame(msg, values: dict, what: str) -> None:
    frame = msg.header.frame_id
    if frame and frame != values["frame_id"]:
        raise conv.ConversionError(f"header.frame_id: {what} is in frame {frame!r}, expected "
                                   f"{values['frame_id']!r}")


def grid_workspace(msg, values: dict):
    """The workspace of an OccupancyGrid on ``map``; ConversionError names the field."""
    _check_frame(msg, values, "map")
    try:
        return conv.occupancy_grid_to_workspace(
            msg, unknown_is_occupied=values["unknown_is_occupied"])
    except conv.ConversionError as exc:
        raise conv.ConversionError(f"{proto.TOPIC_MAP}: {exc}") from exc


def image_workspace(msg, values: dict):
    """The workspace of an occupancy image on ``map_image``, read with the map_image.*
    parameters as map_server reads its PGM; ConversionError names the field."""
    _check_frame(msg, values, "map image")
    try:
        return conv.image_to_workspace(
            msg, values["map_image.resolution"], values["map_image.origin"],
            negate=values["map_image.negate"], occupied_thresh=values["map_image.occupied_thresh"],
            free_thresh=values["map_image.free_thresh"], mode=values["map_image.mode"],
            unknown_is_occupied=values["unknown_is_occupied"])
    except conv.ConversionError as exc:
        raise conv.ConversionError(f"{proto.TOPIC_MAP_IMAGE}: {exc}") from exc
