"""The Nav2-shaped interfaces of planner_node: ComputePathToPose and ComputePathThroughPoses
(actions), IsPathValid (service).

Types from nav2_msgs where it is installed, else the same-shaped metareason_msgs ones
(interfaces.py); an interface whose type neither provides is not served (the log says so).
Codes are Nav2's, read from the result type's own constants. A new goal on either action
preempts the plan being executed (whichever asked for it), as Nav2's planner server does; cancel
stops the plan and answers with the best path so far.
"""
from __future__ import annotations

import math
import time

import numpy as np
from builtin_interfaces.msg import Duration
from rclpy.action import ActionServer, CancelResponse, GoalResponse

from metareason_ros.core.world.collision import exact_collides
from metareason_ros.nodes import interfaces
from metareason_ros.nodes import protocol as proto
from metareason_ros.nodes.planner_episode import PlanFailure

_NAMES = {number: name for name, number in interfaces.NAV2_ERROR_CODES.items()}


def result_code(result_type, code: str) -> int:
    """Nav2's number for one of this package's failure codes, from ``result_type``'s constants
    (ComputePathToPose: 2xx, ComputePathThroughPoses: 3xx)."""
    direct = getattr(result_type, code, None)
    if isinstance(direct, int):
        return direct
    name = _NAMES[interfaces.nav2_error_code(code)]
    return int(getattr(result_type, name, interfaces.NAV2_ERROR_CODES[name]))


def _accessor(name: str, nav2_only: bool = False):
    fn = getattr(interfaces, name, None)
    return fn(nav2_only) if fn is not None else (None, None)


def invalid_poses(workspace, robot, poses) -> list:
    """Indices of ``poses`` ((N, 3)) where the robot's footprint leaves the map or touches an
    obstacle of ``workspace``."""
    bad = []
    inside = workspace.in_bounds(poses[:, 0], poses[:, 1]) if len(poses) else []
    for i, (x, y, yaw) in enumerate(poses):
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)) or not inside[i] \
                or exact_collides(workspace, robot, x, y, yaw):
            bad.append(i)
    return bad


class Nav2Servers:
    """The actions and the service for ``node`` (a PlannerNode), made at configure."""

    def __init__(self, node, callback_group):
        self.node = node
        self.sources = {}
        self._goal = None  # the goal being executed (either action)
        self._preempted = set()  # goal ids stopped by a newer goal
        self._servers = []
        self._action_types = {}
        self._service = None
        log = node.get_logger()
        self.nav2_mode = bool(node.get_parameter("planner_server_mode").value)
        if self.nav2_mode:
            self.to_pose, self.through = (proto.NAV2_ACTION_COMPUTE_PATH,
                                          proto.NAV2_ACTION_COMPUTE_THROUGH)
            self.valid = proto.NAV2_SERVICE_IS_PATH_VALID
            if node.get_name() != "planner_server":
                log.warning(f"planner_server_mode: this node is named {node.get_name()!r}; "
                            "bt_navigator's trees and Nav2's lifecycle manager expect "
                            "planner_server (ros2 run ... --ros-args -r __node:=planner_server)")
        else:
            self.to_pose, self.through = proto.ACTION_COMPUTE_PATH, proto.ACTION_COMPUTE_THROUGH
            self.valid = proto.SERVICE_IS_PATH_VALID
        for accessor, name, execute in (
                ("compute_path_to_pose", self.to_pose, self._execute_to_pose),
                ("compute_path_through_poses", self.through, self._execute_through_poses)):
            action_type, source = _accessor(accessor, self.nav2_mode)
            if action_type is None:
                log.warning(f"no action '{name}': " + (
                    "nav2_msgs does not import here (scripts/build_msgs.py builds its "
                    "Jazzy definitions into the venv; an apt ROS has ros-jazzy-nav2-msgs)"
                    if self.nav2_mode else "neither nav2_msgs nor metareason_msgs has its "
                    "type here (bash scripts/dev.sh builds metareason_msgs)"))
                continue
            self.sources[name] = source
            self._action_types[name] = action_type
            self._servers.append(ActionServer(
                node, action_type, name, execute, goal_callback=self._on_goal_request,
                cancel_callback=self._on_cancel, handle_accepted_callback=self._on_accepted,
                callback_group=callback_group))
        srv_type, source = _accessor("is_path_valid", self.nav2_mode)
        if srv_type is None:
            log.warning(f"no service '{self.valid}': no IsPathValid type here")
        else:
            self.sources[self.valid] = source
            self._service = node.create_service(srv_type, self.valid,
                                                self._on_is_path_valid,
                                                callback_group=callback_group)

    @property
    def names(self) -> list:
        return list(self.sources)

    def destroy(self) -> None:
        for server in self._servers:
            server.destroy()
        self._servers = []
        if self._service is not None:
            self.node.destroy_service(self._service)
            self._service = None

    # ------------------------------------------------------------------ goal handling
    def _on_goal_request(self, goal_request) -> GoalResponse:
        node = self.node
        if not node.serving:
            node.get_logger().warning("goal rejected: the node is not active")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_accepted(self, goal_handle) -> None:
        """A new goal preempts the one being executed (Nav2's planner server does the same)."""
        old = self._goal
        if old is not None and old.is_active:
            self._preempted.add(bytes(old.goal_id.uuid))
            self.node.episodes.stop("preempted")
        goal_handle.execute()

    def _on_cancel(self, goal_handle) -> CancelResponse:
        if self._goal is goal_handle:
            self.node.episodes.stop("canceled")
        return CancelResponse.ACCEPT

    def _finish(self, goal_handle, result, out, t0: float, result_type):
        result.path = out.path
        seconds = time.monotonic() - t0
        result.planning_time = Duration(sec=int(seconds), nanosec=int((seconds % 1) * 1e9))
        result.error_code = result_code(result_type, out.code)
        result.error_msg = "" if out.code == "NONE" else f"{out.code}: {out.reason}"
        gid = bytes(goal_handle.goal_id.uuid)
        if gid in self._preempted:
            self._preempted.discard(gid)
            if out.code == "NONE":
                result.error_msg = "preempted by a newer goal: the path so far"
            goal_handle.abort()
        elif goal_handle.is_cancel_requested:
            goal_handle.canceled()
        elif out.code == "NONE":
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return result

    def _run(self, goal_handle, name: str, goals, legs_feedback: bool):
        t0 = time.monotonic()
        self._goal = goal_handle
        req = goal_handle.request
        action_type = self._action_types[name]
        result_type = action_type.Result
        result = result_type()
        fb_type = getattr(action_type, "Feedback", None)
        has_feedback = fb_type is not None and hasattr(fb_type(), "best_cost")

        def feedback(leg, legs, step, steps, cost):
            fb = fb_type()
            if legs_feedback:
                fb.leg, fb.legs = int(leg), int(legs)
            fb.step, fb.steps, fb.best_cost = int(step), int(steps), float(cost)
            fb.elapsed_s = time.monotonic() - t0
            goal_handle.publish_feedback(fb)

        try:
            out = self.node.plan_request(req.start if req.use_start else None, goals, name,
                                   planner_id=req.planner_id, preempt=True,
                                   feedback=feedback if has_feedback else None)
        finally:
            if self._goal is goal_handle:
                self._goal = None
        return self._finish(goal_handle, result, out, t0, result_type)

    def _execute_to_pose(self, goal_handle):
        return self._run(goal_handle, self.to_pose, [goal_handle.request.goal],
                         legs_feedback=False)

    def _execute_through_poses(self, goal_handle):
        return self._run(goal_handle, self.through, list(goal_handle.request.goals),
                         legs_feedback=True)

    # ------------------------------------------------------------------ IsPathValid
    def _nearest_to_robot(self, poses) -> int:
        """Index of the pose nearest the robot (in the plane), 0 when its pose is unknown."""
        if not len(poses):
            return 0
        try:
            x, y, _ = self.node.frames.robot_pose(strict=False)
        except PlanFailure as exc:
            self.node.get_logger().info(f"{self.valid}: the robot's pose is "
                                        f"not known ({exc.reason}): every pose checked")
            return 0
        return int(np.argmin(np.hypot(poses[:, 0] - x, poses[:, 1] - y)))

    def _on_is_path_valid(self, request, response):
        """As Jazzy's planner_server: the path (in the global frame; a path in another frame is
        transformed first) is checked with the robot's footprint on the current map's
        obstacles (lethal cells with ``map_kind: costmap``) from the pose nearest the robot
        onward: poses already driven never invalidate it. Where the robot's pose is not known
        (no TF, initialpose or start), every pose is checked. ``invalid_pose_indices`` (an
        extension of ours) names the failing poses in the path's own numbering."""
        node = self.node
        response.is_valid = False
        response.invalid_pose_indices = []
        state = node.maps.state
        n = len(request.path.poses)
        if state.status != "ready":
            node.get_logger().warning(f"{self.valid}: no map to check "
                                      f"against ({state.status}): every pose invalid")
            response.invalid_pose_indices = list(range(n))
            return response
        try:
            poses = node.frames.path_in_global_frame(request.path)
        except Exception as exc:  # noqa: BLE001 - a TF failure: nothing can be checked
            node.get_logger().warning(f"{self.valid}: {exc}")
            response.invalid_pose_indices = list(range(n))
            return response
        first = self._nearest_to_robot(poses)
        bad = [first + i for i in invalid_poses(state.workspace, node.robot, poses[first:])]
        response.is_valid = not bad and n > 0
        response.invalid_pose_indices = [int(i) for i in bad]
        return response
