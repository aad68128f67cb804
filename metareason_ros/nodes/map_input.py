"""The map and robot both nodes read: ``map`` (nav_msgs/OccupancyGrid) or ``map_image``
(sensor_msgs/Image with map_server's thresholds as parameters), and the footprint.

One set of parameters and one conversion for the planner and the meta-reasoner, so the
normaliser predicts the optimum on the same workspace, for the same robot, that the planner
plans on, whichever topic brought the map. The shipped params file gives these in its shared
``/**`` section.
"""
from __future__ import annotations

import math

from rcl_interfaces.msg import FloatingPointRange, IntegerRange

from metareason_ros.core.world.robot import L_SHAPE, FootprintError, Robot
from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import protocol as proto

MAP_MODES = ("trinary", "scale", "raw")
MAP_KINDS = ("occupancy", "costmap")


def float_range(lo, hi):
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


def int_range(lo, hi):
    return [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]


# name -> (default, description, extra descriptor fields), as the nodes' PARAMETERS.
ROBOT_PARAMETERS = {
    # dynamic typing: a flat double array, or Nav2's string "[[x, y], ...]"
    "footprint": ([float(v) for xy in L_SHAPE for v in xy],
                  "robot footprint polygon in the robot frame (metres): a flat [x0, y0, x1, y1, "
                  "...] or Nav2's string \"[[x0, y0], [x1, y1], ...]\"; default the paper's L "
                  "shape; \"[]\" or an empty list with robot_radius for a round robot",
                  {"read_only": True, "dynamic_typing": True,
                   "additional_constraints": ">= 3 vertices, simple, (0, 0) inside"}),
    "robot_radius": (0.0, "a round robot of this radius (m) instead of the footprint (as Nav2's "
                     "robot_radius; 0: use the footprint)",
                     {"read_only": True, "floating_point_range": float_range(0.0, 1e6)}),
    "footprint_padding": (0.0, "metres added around the footprint on every side (as Nav2's "
                          "footprint_padding)",
                          {"read_only": True, "floating_point_range": float_range(0.0, 1e6)}),
}
MAP_PARAMETERS = {
    **ROBOT_PARAMETERS,
    "map_kind": ("occupancy", "what the values of an OccupancyGrid on map mean: occupancy "
                 "(map_server: >= occupied_threshold is an obstacle, -1 per "
                 "unknown_is_occupied) or costmap (Nav2's global costmap: 100 lethal is an "
                 "obstacle, 1-99 inflation and inscribed are free, -1 per allow_unknown)",
                 {"read_only": True, "additional_constraints": "occupancy or costmap"}),
    "occupied_threshold": (65, "map_kind occupancy: OccupancyGrid cells with a value >= this "
                           "(0..100) are obstacles (map_server publishes 100 for occupied)",
                           {"integer_range": int_range(1, 100)}),
    "allow_unknown": (True, "map_kind costmap: unknown cells (-1) are free (Nav2's "
                      "allow_unknown; false: obstacles)", {}),
    "map_subscribe_transient_local": (True, "subscribe to the map transient-local, as "
                                      "map_server and Nav2's costmap publisher publish it; "
                                      "false for a volatile publisher", {"read_only": True}),
    "message_format": ("auto", "metareason/profile and metareason/stop as typed messages "
                       "(metareason_msgs/Profile, Decision) or Float64MultiArray arrays "
                       "(compatibility); auto: typed where built. Both nodes must agree",
                       {"read_only": True, "additional_constraints": "auto, typed or arrays"}),
    "frame_id": ("map", "frame of maps, requests and paths (a map in another frame is "
                 "rejected)", {"read_only": True}),
    "unknown_is_occupied": (True, "map_kind occupancy (and map_image): treat unknown map "
                            "cells (-1) as obstacles", {}),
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


def robot_from_values(values: dict) -> Robot:
    """The robot the parameters describe (footprint, or robot_radius, then footprint_padding);
    FootprintError names the parameter."""
    fp, radius = values["footprint"], values["robot_radius"] or 0.0
    if isinstance(fp, str):
        empty = fp.strip() in ("", "[]")
        custom = not empty
    else:
        fp = list(fp or [])
        empty = not fp
        custom = not empty and fp != [float(v) for xy in L_SHAPE for v in xy]
    if radius > 0:
        if custom:
            raise FootprintError("robot_radius: give a footprint or a robot_radius, not both "
                                 "(set footprint to \"[]\" for a round robot)")
        robot = Robot.circle(radius)
    elif empty:
        raise FootprintError("footprint: empty; give a polygon, or robot_radius > 0")
    elif isinstance(fp, str):
        robot = Robot.from_nav2(fp)
    else:
        robot = Robot.from_flat(fp)
    return robot.padded(values["footprint_padding"] or 0.0)


def map_qos(values: dict):
    return proto.MAP_QOS if values["map_subscribe_transient_local"] else proto.MAP_QOS_VOLATILE


def validate_map_values(values: dict) -> str | None:
    """The reason the shared parameters among ``values`` are invalid, or None."""
    try:
        robot_from_values(values)
    except FootprintError as exc:
        return str(exc)
    try:
        proto.resolve_format(values["message_format"])
    except ValueError as exc:
        return str(exc)
    if not values["frame_id"]:
        return "frame_id: must not be empty"
    if values.get("map_kind", "occupancy") not in MAP_KINDS:
        return f"map_kind: must be occupancy or costmap, got {values['map_kind']!r}"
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


def grid_workspace(msg, values: dict, grid=None):
    """The workspace of an OccupancyGrid on ``map`` (``grid``: its values with costmap patches
    applied, else the message's own); ConversionError names the field."""
    _check_frame(msg, values, "map")
    try:
        if values.get("map_kind") == "costmap":
            return conv.costmap_to_workspace(msg, allow_unknown=values["allow_unknown"],
                                             values=grid)
        return conv.occupancy_grid_to_workspace(
            msg, unknown_is_occupied=values["unknown_is_occupied"],
            occupied_threshold=values["occupied_threshold"], values=grid)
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
