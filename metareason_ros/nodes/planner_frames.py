"""Where poses are: the robot's pose from TF, and request poses in other frames transformed
into the global frame, as Nav2's planner server does (Nav2's parameter names and defaults:
``global_frame`` map, ``robot_base_frame`` base_link, ``transform_tolerance`` 0.3 s, the
costmap's: how long a lookup waits for a transform to exist, not an age limit).

TF comes from tf_lookup.py (tf2_ros where it imports, else the latest transforms of ``/tf`` and
``/tf_static``); where neither is available, poses must already be in the global frame and the
robot's pose comes from ``initialpose`` or the ``start`` parameter. A transform that is unknown
after that wait is Nav2's TF_ERROR (202), the frames named.
"""
from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup

from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes.planner_episode import PlanFailure
from metareason_ros.nodes.tf_lookup import TfListener, TransformUnavailable


def _tf_listener(node):
    """(TfListener, its TransformUnavailable) where a TF reader is importable, else Nones."""
    try:
        return TfListener(node, MutuallyExclusiveCallbackGroup()), TransformUnavailable
    except Exception as exc:  # noqa: BLE001 - no tf2_msgs here: no TF
        node.get_logger().warning(f"no TF: {exc}")
        return None, None


def path_poses(path_msg) -> list:
    """(frame, (x, y, yaw)) of each pose of a nav_msgs/Path (a pose's own frame, else the
    path's)."""
    frame = path_msg.header.frame_id
    return [(p.header.frame_id or frame, conv.pose_to_xyyaw(p)) for p in path_msg.poses]


class Frames:
    """The frames of ``node`` (its parameters ``global_frame``, ``robot_base_frame``,
    ``transform_tolerance``, ``start``)."""

    def __init__(self, node):
        self.node = node
        self.initial_pose: PoseStamped | None = None
        self.tf, self._unavailable = _tf_listener(node)

    @property
    def source(self) -> str:
        """Where TF comes from: tf2_ros, tf2_msgs (this package's chain lookup) or none."""
        return getattr(self.tf, "backend", None) or "none"

    def close(self) -> None:
        if self.tf is not None:
            self.tf.close()
            self.tf = None

    @property
    def global_frame(self) -> str:
        return self.node.get_parameter("global_frame").value

    def _tolerance(self) -> float:
        return self.node.get_parameter("transform_tolerance").value

    def on_initial_pose(self, msg) -> None:
        ps = PoseStamped()
        ps.header = msg.header
        ps.pose = msg.pose.pose
        self.initial_pose = ps

    def to_global(self, frame: str, pose, which: str, stamp_s: float = 0.0):
        """``pose`` ((x, y, yaw) in ``frame``, stamped ``stamp_s``: transformed at that time
        where tf2_ros is available, else with the latest transform) in the global frame;
        PlanFailure WRONG_FRAME (Nav2's TF_ERROR, 202) when no transform comes within
        transform_tolerance."""
        target = self.global_frame
        if not frame or frame == target:
            return pose
        if self.tf is None:
            raise PlanFailure("WRONG_FRAME", f"{which} is in frame {frame!r}, expected "
                              f"{target!r}: this node has no TF reader here (transform it "
                              "first)")
        try:
            return self.tf.transform_pose(*pose, frame, target, self._tolerance(), stamp_s)
        except self._unavailable as exc:
            raise PlanFailure("WRONG_FRAME", f"{which} is in frame {frame!r}: no transform to "
                              f"{target!r}: {exc}") from None

    def path_in_global_frame(self, path_msg) -> np.ndarray:
        """A nav_msgs/Path's poses as an (N, 3) array in the global frame (ValueError when a
        pose cannot be transformed)."""
        out = []
        for i, (frame, pose) in enumerate(path_poses(path_msg)):
            try:
                out.append(self.to_global(frame, pose, f"pose {i}"))
            except PlanFailure as exc:
                raise ValueError(exc.reason) from None
        return np.asarray(out, dtype=float).reshape(-1, 3)

    def robot_pose(self, strict: bool):
        """Where the robot is: TF (global_frame -> robot_base_frame) where this node reads TF;
        else (not ``strict``, or no TF reader) the last initialpose, else the ``start``
        parameter. PlanFailure TF_ERROR when none is known."""
        node = self.node
        base, target = node.get_parameter("robot_base_frame").value, self.global_frame
        tf_reason = "this node has no TF reader here"
        if self.tf is not None:
            try:
                return tuple(self.tf.lookup_pose(target, base, self._tolerance()))
            except self._unavailable as exc:
                tf_reason = str(exc)
                if strict:
                    raise PlanFailure("TF_ERROR", f"use_start is false and the robot's pose "
                                      f"({target!r} -> {base!r}) is not known: "
                                      f"{tf_reason}") from None
        if self.initial_pose is not None:
            return self.to_global(self.initial_pose.header.frame_id,
                                  conv.pose_to_xyyaw(self.initial_pose), "initialpose")
        start = node.get_parameter_or("start", None)
        if start is not None and start.value is not None and len(start.value) == 3:
            return tuple(float(x) for x in start.value)
        raise PlanFailure("TF_ERROR", f"use_start is false and the robot's pose is not known "
                          f"({tf_reason}; no initialpose received, no start parameter)")

    def request_poses(self, start_msg, goal_msgs) -> list:
        """[start, goal 1, ...] as (x, y, yaw) in the global frame (``start_msg`` None: the
        robot's pose); PlanFailure for an invalid or untransformable pose."""
        pairs = [("start", start_msg)] + [
            ("goal" if len(goal_msgs) == 1 else f"goal {i}", g) for i, g in enumerate(goal_msgs)]
        out = []
        for which, ps in pairs:
            if ps is None:
                pose = self.robot_pose(strict=True)
            else:
                pose = conv.pose_to_xyyaw(ps)
                if not all(math.isfinite(v) for v in pose):
                    code = "START_INVALID" if which == "start" else "GOAL_INVALID"
                    raise PlanFailure(code, f"{which} pose has NaN or infinity, or its "
                                      f"orientation is not a rotation: "
                                      f"{tuple(round(v, 4) for v in pose)}")
                pose = self.to_global(ps.header.frame_id, pose, which,
                                      conv.stamp_to_float(ps.header.stamp))
            out.append(tuple(float(v) for v in pose))
        return out
