"""ROS messages <-> the core's types: OccupancyGrid / Image -> Workspace, poses, paths.

Pure functions on message objects: no ROS context, no node, so they are unit-tested on real
message instances (test/test_conversions.py). Poses are (x, y, yaw) tuples in the map frame,
paths (N, 3) arrays, maps :class:`~metareason_ros.core.world.workspace.Workspace` objects.
"""
from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import Pose, PoseStamped, PoseWithCovarianceStamped, Quaternion
from nav_msgs.msg import OccupancyGrid, Path
from sensor_msgs.msg import Image

from metareason_ros.core.world.workspace import Workspace, WorkspaceError

IMAGE_ENCODINGS = ("mono8", "8UC1")


class ConversionError(ValueError):
    """A message that cannot be converted; the text names the field and the problem."""


# --------------------------------------------------------------------------- time
def stamp_to_float(stamp) -> float:
    """builtin_interfaces/Time -> seconds as a float (0.0 for an unset stamp)."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


# --------------------------------------------------------------------------- poses
def yaw_from_quaternion(q) -> float:
    """Yaw (rotation about z) of a geometry_msgs/Quaternion; NaN if it is not a rotation.

    The quaternion need not be normalised; a zero or non-finite one gives NaN, which the planner
    then reports as an invalid pose rather than silently planning with yaw 0.
    """
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    n = x * x + y * y + z * z + w * w
    if not math.isfinite(n) or n < 1e-12:
        return math.nan
    # atan2(2(wz + xy), w^2 + x^2 - y^2 - z^2): both terms scale with |q|^2, so no normalising.
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


def quaternion_from_yaw(yaw: float) -> Quaternion:
    """The rotation about z by ``yaw``; a non-finite yaw gives a NaN quaternion (invalid)."""
    q = Quaternion()
    h = 0.5 * float(yaw)
    if not math.isfinite(h):
        q.z = q.w = math.nan
        return q
    q.z = math.sin(h)
    q.w = math.cos(h)
    return q


def pose_to_xyyaw(pose) -> tuple[float, float, float]:
    """Pose, PoseStamped or PoseWithCovarianceStamped -> (x, y, yaw); z is ignored.

    NaN or infinity in the position, or an orientation that is no rotation, come back as NaN
    components (the planning core rejects them with ``START_INVALID`` / ``GOAL_INVALID``).
    """
    if isinstance(pose, PoseWithCovarianceStamped):
        pose = pose.pose.pose
    elif isinstance(pose, PoseStamped):
        pose = pose.pose
    if not isinstance(pose, Pose):
        raise ConversionError(f"pose: expected a geometry_msgs Pose, got {type(pose).__name__}")
    return (float(pose.position.x), float(pose.position.y), yaw_from_quaternion(pose.orientation))


def xyyaw_to_pose(x: float, y: float, yaw: float) -> Pose:
    p = Pose()
    p.position.x = float(x)
    p.position.y = float(y)
    p.orientation = quaternion_from_yaw(yaw)
    return p


def pose_stamped(x: float, y: float, yaw: float, frame_id: str = "map",
                 stamp=None) -> PoseStamped:
    ps = PoseStamped()
    ps.header.frame_id = frame_id
    if stamp is not None:
        ps.header.stamp = stamp
    ps.pose = xyyaw_to_pose(x, y, yaw)
    return ps


# --------------------------------------------------------------------------- paths
def path_to_msg(poses, frame_id: str = "map", stamp=None) -> Path:
    """(N, 3) array of (x, y, yaw) -> nav_msgs/Path (every pose with the path's header)."""
    msg = Path()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    arr = np.asarray(poses, dtype=float).reshape(-1, 3)
    msg.poses = [pose_stamped(x, y, yaw, frame_id, msg.header.stamp) for x, y, yaw in arr]
    return msg


def path_from_msg(msg: Path) -> np.ndarray:
    """nav_msgs/Path -> (N, 3) array of (x, y, yaw)."""
    if not msg.poses:
        return np.zeros((0, 3))
    return np.array([pose_to_xyyaw(p) for p in msg.poses], dtype=float)


def path_length(poses) -> float:
    """Length in metres of the polyline through the poses' positions (yaw ignored)."""
    arr = np.asarray(poses, dtype=float).reshape(-1, 3)
    if len(arr) < 2:
        return 0.0
    return float(np.sum(np.hypot(np.diff(arr[:, 0]), np.diff(arr[:, 1]))))


# --------------------------------------------------------------------------- maps
def _origin_of(pose: Pose, field: str) -> tuple[float, float]:
    ox, oy = float(pose.position.x), float(pose.position.y)
    if not (math.isfinite(ox) and math.isfinite(oy)):
        raise ConversionError(f"{field}.position: must be finite, got ({ox}, {oy})")
    yaw = yaw_from_quaternion(pose.orientation)
    if not math.isfinite(yaw):
        raise ConversionError(f"{field}.orientation: not a rotation (zero or NaN quaternion)")
    if abs(yaw) > 1e-6:
        raise ConversionError(f"{field}.orientation: yaw {yaw:.4f} rad; rotated maps are not "
                              "supported (publish the map with an unrotated origin)")
    return ox, oy


def _int8s(data) -> np.ndarray:
    """A message's int8[] field as a flat numpy array (a view where the field is a buffer)."""
    try:
        return np.frombuffer(data, dtype=np.int8)
    except (TypeError, ValueError):
        return np.asarray(data, dtype=np.int16).astype(np.int8)


def grid_values(msg: OccupancyGrid) -> np.ndarray:
    """The (height, width) int8 values of an OccupancyGrid (row 0 at the origin); a data
    length that is not width x height raises ConversionError."""
    width, height = int(msg.info.width), int(msg.info.height)
    if width <= 0 or height <= 0:
        raise ConversionError(f"info.width/info.height: must be > 0, got {width} x {height}")
    flat = _int8s(msg.data)
    if flat.size != width * height:
        raise ConversionError(f"data: length {flat.size} does not match info.width x "
                              f"info.height = {width} x {height} = {width * height}")
    return flat.reshape(height, width)


def apply_grid_update(values: np.ndarray, msg) -> np.ndarray:
    """A copy of ``values`` with map_msgs/OccupancyGridUpdate ``msg``'s patch written in (the
    patch's x, y, width, height in cells of the grid, data row-major from (x, y));
    ConversionError names the field of a patch that does not fit the grid."""
    h, w = values.shape
    x, y, pw, ph = int(msg.x), int(msg.y), int(msg.width), int(msg.height)
    if x < 0 or y < 0 or pw < 0 or ph < 0 or x + pw > w or y + ph > h:
        raise ConversionError(f"x/y/width/height: the patch {pw} x {ph} at ({x}, {y}) does not "
                              f"fit the {w} x {h} map; patch refused, the map kept")
    data = _int8s(msg.data)
    if data.size != pw * ph:
        raise ConversionError(f"data: length {data.size} does not match width x height = "
                              f"{pw} x {ph}; patch refused, the map kept")
    out = values.copy()
    out[y:y + ph, x:x + pw] = data.reshape(ph, pw)
    return out


def occupancy_grid_to_workspace(msg: OccupancyGrid, *, unknown_is_occupied: bool = True,
                                occupied_threshold: int = 65,
                                values: np.ndarray | None = None) -> Workspace:
    """nav_msgs/OccupancyGrid -> Workspace (row 0 = the row at the origin, as in the message).

    Cells >= ``occupied_threshold`` (0..100) are occupied; -1 (unknown) is occupied unless
    ``unknown_is_occupied`` is False. Raises :class:`ConversionError` naming the field for a
    data length that is not width x height, a resolution that is not > 0, a rotated or NaN origin.
    """
    info = msg.info
    res = float(info.resolution)
    if not (math.isfinite(res) and res > 0):
        raise ConversionError(f"info.resolution: must be a finite number > 0 (m/cell), got {res}")
    ox, oy = _origin_of(info.origin, "info.origin")
    grid = grid_values(msg) if values is None else values
    try:
        return Workspace.from_array(grid.astype(np.int16), res, (ox, oy),
                                    unknown_is_occupied=unknown_is_occupied,
                                    occupied_threshold=occupied_threshold)
    except WorkspaceError as exc:
        raise ConversionError(str(exc)) from exc


# Nav2's costmap values as published on an OccupancyGrid (nav2_costmap_2d's cost translation).
COSTMAP_LETHAL = 100
COSTMAP_INSCRIBED = 99


def costmap_to_workspace(msg: OccupancyGrid, *, allow_unknown: bool = True,
                         values: np.ndarray | None = None) -> Workspace:
    """Nav2's global costmap (0 free, 1-98 inflation, 99 inscribed, 100 lethal, -1 unknown) ->
    Workspace: the lethal cells are the obstacles; unknown cells are free with
    ``allow_unknown`` (as Nav2's planners), else obstacles.

    Why lethal only: the planner checks the robot's real footprint against the obstacles, so
    the inflation band (the robot already drawn around them) must not count a second time.
    """
    return occupancy_grid_to_workspace(msg, unknown_is_occupied=not allow_unknown,
                                       occupied_threshold=COSTMAP_LETHAL, values=values)


def workspace_to_occupancy_grid(ws: Workspace, frame_id: str = "map", stamp=None) -> OccupancyGrid:
    """Workspace -> nav_msgs/OccupancyGrid (100 occupied, 0 free)."""
    msg = OccupancyGrid()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
        msg.info.map_load_time = stamp
    msg.info.resolution = float(ws.resolution)
    msg.info.width = ws.width
    msg.info.height = ws.height
    msg.info.origin.position.x = ws.origin_x
    msg.info.origin.position.y = ws.origin_y
    msg.info.origin.orientation.w = 1.0
    msg.data = np.where(ws.occupied, 100, 0).astype(np.int8).ravel().tolist()
    return msg


def image_to_workspace(msg: Image, resolution: float, origin=(0.0, 0.0, 0.0), *,
                       negate: int = 0, occupied_thresh: float = 0.65,
                       free_thresh: float = 0.196, mode: str = "trinary",
                       unknown_is_occupied: bool = True) -> Workspace:
    """sensor_msgs/Image (mono8 or 8UC1, first row = top of the map) -> Workspace.

    Thresholds as map_server's: p = (255 - pixel) / 255 (pixel / 255 with ``negate``); p >
    ``occupied_thresh`` is occupied, p < ``free_thresh`` free, anything between unknown
    (``trinary``/``scale``; ``raw`` treats it as free). Resolution and origin come from the caller
    (the planner node's ``map_image.*`` parameters), as from a map_server YAML.
    """
    if msg.encoding not in IMAGE_ENCODINGS:
        raise ConversionError(f"encoding: {msg.encoding!r} is not supported; publish "
                              f"{' or '.join(IMAGE_ENCODINGS)}")
    width, height, step = int(msg.width), int(msg.height), int(msg.step)
    if width <= 0 or height <= 0:
        raise ConversionError(f"width/height: must be > 0, got {width} x {height}")
    if step < width:
        raise ConversionError(f"step: {step} bytes per row is less than width {width}")
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if raw.size < step * (height - 1) + width:
        raise ConversionError(f"data: length {raw.size} is too short for {height} rows of "
                              f"step {step} (need {step * height})")
    if mode not in ("trinary", "scale", "raw"):
        raise ConversionError(f"mode: must be trinary, scale or raw, got {mode!r}")
    if not (0.0 <= free_thresh <= occupied_thresh <= 1.0):
        raise ConversionError(f"thresholds: need 0 <= free_thresh ({free_thresh}) <= "
                              f"occupied_thresh ({occupied_thresh}) <= 1")
    padded = np.zeros(step * height, dtype=np.uint8)
    padded[:min(raw.size, padded.size)] = raw[:padded.size]
    pix = padded.reshape(height, step)[:, :width].astype(np.float64)
    p = pix / 255.0 if negate else (255.0 - pix) / 255.0
    occupied = p > occupied_thresh
    if mode in ("trinary", "scale"):
        unknown = (p >= free_thresh) & ~occupied
        if unknown_is_occupied:
            occupied = occupied | unknown
    try:
        ox, oy = float(origin[0]), float(origin[1])
        yaw = float(origin[2]) if len(origin) > 2 else 0.0
    except (TypeError, ValueError, IndexError) as exc:
        raise ConversionError(f"origin: expected [x, y, yaw], got {origin!r}") from exc
    if abs(yaw) > 1e-9:
        raise ConversionError(f"origin: yaw {yaw} not supported; rotated maps must have yaw 0")
    try:
        return Workspace(np.flipud(occupied), resolution, ox, oy)
    except WorkspaceError as exc:
        raise ConversionError(str(exc)) from exc


def workspace_to_image(ws: Workspace, stamp=None, frame_id: str = "map") -> Image:
    """Workspace -> mono8 sensor_msgs/Image as map_server stores it (0 occupied, 254 free)."""
    msg = Image()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    pix = np.where(np.flipud(ws.occupied), 0, 254).astype(np.uint8)
    msg.height, msg.width = pix.shape
    msg.encoding = "mono8"
    msg.is_bigendian = 0
    msg.step = msg.width
    msg.data = pix.tobytes()
    return msg
