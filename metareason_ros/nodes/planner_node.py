"""planner_node: anytime OMPL planning on the robot's map, stopped by a meta-reasoner.

Translation only: messages and parameters become calls of ``core.planning`` (the same
``PlanningContext.plan`` that the CLI and dataset generation use), run in a planning worker
process (``core.planning.worker``): OMPL's ``solve()`` holds the GIL of the process it runs in,
and this node's process must stay free to answer DDS traffic on time. A worker that crashes
fails its request with PLANNER_CRASHED; the next request starts a fresh one.

What lives where: parameters and their checks in planner_config.py, the map and the worker in
planner_maps.py, one episode (profile, decisions, outcome) in planner_episode.py, the
Nav2-shaped actions and IsPathValid in planner_nav2.py; this module wires them to the node's
lifecycle and turns requests (action, service, topic) into episodes.

- ``map`` (nav_msgs/OccupancyGrid: a map_server map, or Nav2's global costmap with ``map_kind:
  costmap``) or ``map_image`` (sensor_msgs/Image) -> the worker's collision structures, built
  when the map arrives; a map whose obstacles did not change is not built again, a changed one
  is built while requests plan on the current one (planner_maps.py).
- ``metareason/compute_path_to_pose`` and ``metareason/compute_path_through_poses`` (shaped
  like Nav2's: nav2_msgs where it is installed, else metareason_msgs), ``make_plan``
  (nav_msgs/srv/GetPlan) and ``metareason/goal_pose``; ``metareason/is_path_valid``. Nav2's
  planner ids (``planner_plugins``), its frames (``global_frame``, ``robot_base_frame``,
  ``transform_tolerance``: the robot's pose from TF for ``use_start: false``, poses in other
  frames transformed) and its error codes.
- Managed (lifecycle) node: configure starts the planning worker and the map input (maps are
  built while inactive), activate serves requests, deactivate stops a running plan, cleanup
  releases everything; a transition the current state does not offer is refused and the node
  keeps serving (_managed.py). ``autostart_node`` (Nav2's, default false) configures and
  activates at start-up without a manager; ``bond_heartbeat_period`` <= 0 turns the bond off.
- Failures: Nav2's code in the action result; for make_plan an empty path; always a warning in
  the log and a ``diagnostics`` status with the code (NO_MAP, INVALID_MAP, TF_ERROR,
  START_INVALID / GOAL_INVALID (NaN), START_OUTSIDE_MAP, GOAL_OUTSIDE_MAP, START_OCCUPIED,
  GOAL_OCCUPIED, TIMEOUT (no path in phase1_time), NO_VALID_PATH, NO_VIAPOINTS_GIVEN, BUSY,
  INVALID_PLANNER, PLANNER_CRASHED, CANCELED, INACTIVE).
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.lifecycle import TransitionCallbackReturn

from metareason_ros.core.planning.planner import PlanningError
from metareason_ros.core.planning.worker import WorkerCrashed
from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import protocol as proto
from metareason_ros.nodes._listener import make_listener
from metareason_ros.nodes._managed import ManagedNode
from metareason_ros.nodes._runner import StartupError, destroy_all, run
from metareason_ros.nodes.map_input import map_qos, robot_from_values
from metareason_ros.nodes.planner_config import (PARAMETERS, footprint_fit_warning,
                                                 nav2_plugin_warnings,
                                                 parse_planner_params, plugin_parameters,
                                                 run_config, validate)
from metareason_ros.nodes.planner_episode import EpisodeRunner, PlanFailure, pose_failure
from metareason_ros.nodes.planner_frames import Frames
from metareason_ros.nodes.planner_maps import MapKeeper, MapUnavailable
from metareason_ros.nodes.planner_nav2 import Nav2Servers

__all__ = ["PARAMETERS", "PlannerNode", "main", "parse_planner_params", "validate"]

NODE_NAME = "planner_node"
PREEMPT_WAIT_S = 10.0  # a preempted plan answers within ms; this bounds a hung worker


@dataclass
class Outcome:
    """What a request produced: the path (empty on failure) and the code (NONE or a failure)."""

    path: Path
    code: str
    reason: str


class PlannerNode(ManagedNode):
    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, PARAMETERS, **kwargs)
        ids = self.get_parameter("planner_plugins").value or []
        reason = validate(self._values())  # before the ids' own parameters: the ids are checked
        if not reason:
            self._declare(plugin_parameters(ids))
            reason = validate(self._values())
        if reason:
            raise StartupError(f"invalid parameter: {reason}")
        self.add_on_set_parameters_callback(self._on_set_parameters)
        v = self._values()
        self.frame_id = v["frame_id"]
        self.robot = robot_from_values(v)
        self._fmt = proto.resolve_format(v["message_format"])
        self.serving = False
        self.maps = MapKeeper(self.robot, self.get_logger(), self._diag, v["instances"])
        self.episodes = EpisodeRunner(self)
        self._busy_cond = threading.Condition()
        self._busy = False
        self._request_count = 0
        self._shutting_down = False
        self._listener = self._listener_node = None
        self._nav2 = None
        self._fit_warned = None
        self.frames = Frames(self)
        self._start_lifecycle()

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state) -> TransitionCallbackReturn:
        """Start the planning worker and the map input: maps are built while inactive."""
        self._warn_unused_parameters()
        for line in nav2_plugin_warnings(self._values()):
            self.get_logger().warning(line)
        try:
            self.maps.start()  # the worker starts now: its imports overlap ours
        except Exception as exc:  # noqa: BLE001 - reported as a failed transition
            return self._configure_failed(f"the planning worker did not start: {exc}")
        plan_group = ReentrantCallbackGroup()  # requests: a second one gets BUSY or preempts
        stop_group = MutuallyExclusiveCallbackGroup()  # decisions, while solve() runs
        pub, sub = self.create_publisher, self.create_subscription
        self._pub_profile = pub(proto.profile_type(self._fmt), proto.TOPIC_PROFILE,
                                proto.PROFILE_QOS)
        self._pub_episode = pub(DiagnosticStatus, proto.TOPIC_EPISODE, proto.EPISODE_QOS)
        self._pub_plan = pub(Path, proto.TOPIC_PLAN, proto.PLAN_QOS)
        made = [(self.destroy_publisher, p) for p in (self._pub_profile, self._pub_episode,
                                                      self._pub_plan)]
        # blocking builds are also serialised by the map keeper's lock
        made += self._map_subscriptions(map_qos(self._values()))
        # Decisions: a thread of their own (_listener.py); an executor subscription in its own
        # callback group where that is not possible.
        dtype = proto.decision_type(self._fmt)
        self._listener, self._listener_node = make_listener(
            self, dtype, proto.TOPIC_STOP, proto.STOP_QOS, self.episodes.on_decision)
        if self._listener is None:
            made.append((self.destroy_subscription, sub(dtype, proto.TOPIC_STOP,
                                                        self.episodes.on_decision,
                                                        proto.STOP_QOS,
                                                        callback_group=stop_group)))
        made.append((self.destroy_subscription, sub(PoseStamped, proto.TOPIC_GOAL,
                                                    self._on_goal, proto.GOAL_QOS,
                                                    callback_group=plan_group)))
        made.append((self.destroy_subscription, sub(PoseWithCovarianceStamped,
                                                    proto.TOPIC_INITIAL_POSE,
                                                    self.frames.on_initial_pose, proto.GOAL_QOS)))
        made.append((self.destroy_service, self.create_service(
            GetPlan, proto.SERVICE_MAKE_PLAN, self._on_make_plan, callback_group=plan_group)))
        self._nav2 = Nav2Servers(self, plan_group)
        self._entities = made
        v = self._values()
        self.get_logger().info(
            f"configured: waiting for a map on '{proto.TOPIC_MAP}' ({v['map_kind']}) or "
            f"'{proto.TOPIC_MAP_IMAGE}'; planner {v['planner']}, planner ids "
            f"{list(v['planner_plugins'])}, running time {v['running_time']:g} s, "
            f"T = {v['steps']}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self.serving = True
        names = (self._nav2.names if self._nav2 else []) + [proto.SERVICE_MAKE_PLAN,
                                                            proto.TOPIC_GOAL]
        self.get_logger().info("ready: serving " + ", ".join(f"'{n}'" for n in names))
        self._bond_start()
        self._diag_state()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.serving = False
        self._stop_running("deactivated")
        self._bond_stop()
        self._diag_state()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._release()
        self.maps.reset()
        return TransitionCallbackReturn.SUCCESS

    def _stop_running(self, reason: str, wait: float = 5.0) -> None:
        """Stop the plan in progress (if any) and wait until it has answered."""
        self.episodes.stop(reason)
        with self._busy_cond:
            self._busy_cond.wait_for(lambda: not self._busy, wait)

    def _release(self) -> None:
        self.serving = False
        self._stop_running("shutdown")
        self._bond_stop()
        if self._nav2 is not None:
            self._nav2.destroy()
            self._nav2 = None
        self._entities = destroy_all(self._entities)
        if self._listener is not None:
            self._listener.close()
            self._listener_node.destroy_node()
            self._listener = self._listener_node = None
        self.maps.close()

    def before_exit(self) -> None:
        """SIGINT/SIGTERM or the shutdown transition: stop a plan in progress (it answers with
        what it has), then release the worker and every entity."""
        with self._busy_cond:
            if self._shutting_down:
                return
            self._shutting_down = True
            self._busy_cond.notify_all()  # a request waiting to preempt gives up
        self._release()  # stops the plan in progress and waits for its answer
        self.frames.close()
        self.get_logger().info("shutting down")

    # ------------------------------------------------------------------ parameters, state
    def _on_set_parameters(self, params) -> SetParametersResult:
        reason = validate(self._values(params))
        if reason:
            self.get_logger().warning(f"parameter change rejected: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _diag_state(self) -> None:
        """Every second: the lifecycle state, the map and the planner, under the node's name."""
        if self._shutting_down:
            return
        state = self._state_label(self.serving)
        m = self.maps.state
        level = DiagnosticStatus.OK if state == "active" and m.status == "ready" else \
            DiagnosticStatus.WARN
        nav2 = self._nav2
        self._diag("state", level, f"{state}, map {m.status}",
                   {"state": state, "map": m.status, "map_size": m.size,
                    "busy": self._busy, "episodes": self.episodes.count,
                    "maps_built": self.maps.builds, "maps_unchanged": self.maps.unchanged,
                    "planner": self.get_parameter("planner").value, "tf": self.frames.source,
                    "bond": self.bond_state,
                    "action": nav2.to_pose if nav2 and nav2.sources else "",
                    "action_type": nav2.sources.get(nav2.to_pose, "") if nav2 else ""})

    # ------------------------------------------------------------------ maps
    def _map_received(self, ws, stamp: float, source: str) -> None:
        self._check_fit(ws)
        self.maps.offer(ws, stamp, source)

    def _map_rejected(self, reason: str, stamp: float, source: str) -> None:
        self.maps.reject(reason, stamp)

    def _check_fit(self, ws) -> None:
        """At a map's arrival, once per map size: say so when the robot cannot fit it at all
        (before its build, which for such a footprint is also slow)."""
        warning = footprint_fit_warning(self.robot, ws, self._values())
        key = (ws.width, ws.height, ws.resolution)
        if warning and key != self._fit_warned:
            self._fit_warned = key
            self.get_logger().warning(warning)
            self._diag("footprint", DiagnosticStatus.WARN, warning,
                       {"footprint": self.robot.flat(), "map_size": f"{ws.width}x{ws.height}"})

    # ------------------------------------------------------------------ requests
    def _on_make_plan(self, request, response):
        response.plan = self.plan_request(request.start, [request.goal], "make_plan").path
        return response

    def _on_goal(self, msg: PoseStamped) -> None:
        try:
            start = conv.pose_stamped(*self.frames.robot_pose(strict=False),
                                      self.frames.global_frame)
        except PlanFailure as exc:
            self._fail("START_INVALID", f"no start for goal_pose: {exc.reason} (publish "
                       "initialpose with RViz '2D Pose Estimate' or set the start parameter)",
                       "goal_pose", self._next_request())
            return
        self.plan_request(start, [msg], "goal_pose")

    def _next_request(self) -> int:
        self._request_count += 1
        return self._request_count

    def _empty_path(self) -> Path:
        p = Path()
        p.header.frame_id = self.frame_id
        p.header.stamp = self.get_clock().now().to_msg()
        return p

    def _fail(self, code: str, reason: str, source: str, request_id: int) -> Outcome:
        self.get_logger().warning(f"{source} request {request_id} failed: {code}: {reason}")
        level = DiagnosticStatus.WARN if code == "BUSY" else DiagnosticStatus.ERROR
        self._diag(source, level, f"{code}: {reason}", {"code": code, "reason": reason,
                                                         "request_id": request_id,
                                                         "source": source})
        return Outcome(self._empty_path(), code, reason)

    def _acquire(self, preempt: bool) -> str:
        """Take the one planning slot: "" when taken, else the failure code (BUSY, CANCELED)."""
        with self._busy_cond:
            if preempt and self._busy and not self._shutting_down:
                self.episodes.stop("preempted")
                self._busy_cond.wait_for(lambda: not self._busy or self._shutting_down,
                                         PREEMPT_WAIT_S)
            if self._shutting_down:
                return "CANCELED"
            if self._busy:
                return "BUSY"
            self._busy = True
            return ""

    def _release_slot(self) -> None:
        with self._busy_cond:
            self._busy = False
            self._busy_cond.notify_all()

    def plan_request(self, start_msg, goal_msgs: list, source: str, *, planner_id: str = "",
               preempt: bool = False, feedback=None) -> Outcome:
        """One request, start to answer: the poses (``start_msg`` None: the robot's, from TF),
        the checks, one episode per leg (start -> goal 1 -> goal 2 ...), the plan published.

        ``preempt``: stop a plan in progress and run this one after it (an action goal);
        otherwise a request while another runs is answered BUSY."""
        rid = self._next_request()
        if not self.serving:
            return self._fail("INACTIVE", "the node is not active (lifecycle state: activate "
                              "it, or start it with autostart_node true)", source, rid)
        if not goal_msgs:
            return self._fail("NO_VIAPOINTS_GIVEN", "goals is empty: give at least one pose",
                              source, rid)
        try:
            poses = self.frames.request_poses(start_msg, goal_msgs)
        except PlanFailure as exc:
            return self._fail(exc.code, exc.reason, source, rid)
        refused = self._acquire(preempt)
        if refused == "CANCELED":
            return self._fail("CANCELED", "the node is shutting down", source, rid)
        if refused:
            return self._fail("BUSY", "another plan is running; one plan at a time (retry "
                              "when it has returned)", source, rid)
        self.episodes.begin_request()
        try:
            return self._plan_legs(poses, source, rid, planner_id, feedback)
        except PlanFailure as exc:
            return self._fail(exc.code, exc.reason, source, rid)
        finally:
            self._release_slot()

    def _plan_legs(self, poses, source, rid, planner_id, feedback) -> Outcome:
        t0 = time.monotonic()
        try:
            state = self.maps.current(self.get_parameter("map_wait_time").value)
        except MapUnavailable as exc:
            raise PlanFailure(exc.code, exc.reason) from None
        waited = time.monotonic() - t0
        if waited > 0.05:
            self.get_logger().info(f"{source} request {rid} waited {waited:.2f} s for the "
                                   "first map to be built")
        try:
            plan = run_config(self._values(), state.workspace, planner_id)
        except (PlanningError, ValueError) as exc:
            raise PlanFailure("INVALID_PLANNER", getattr(exc, "message", None) or str(exc)) \
                from None
        legs = len(poses) - 1
        try:
            worker = self.maps.worker_for(state)
            for i, pose in enumerate(poses):
                which = "start" if i == 0 else "goal"
                try:
                    worker.check_pose(pose, which)
                except PlanningError as exc:
                    failure = pose_failure(exc, self.robot)
                    if legs > 1 and i > 0:
                        failure.reason = f"goal {i - 1}: {failure.reason}"
                    raise failure from None
            parts = []
            for leg in range(legs):
                leg_fb = None if feedback is None else \
                    (lambda step, steps, cost, leg=leg: feedback(leg, legs, step, steps, cost))
                path = self.episodes.run(worker, state, poses[leg], poses[leg + 1], plan.spec,
                                         plan.config, source, rid, leg_fb,
                                         leg=f"{leg}/{legs}" if legs > 1 else "")
                parts.append(path if not parts else path[1:])  # each leg starts where one ends
                stopped = self.episodes.stopped_reason
                if stopped and leg + 1 < legs:
                    raise PlanFailure("CANCELED", f"planning was stopped ({stopped}) after leg "
                                      f"{leg + 1} of {legs}")
        except WorkerCrashed as exc:
            raise PlanFailure("PLANNER_CRASHED", exc.message) from None
        except PlanFailure as exc:
            if legs > 1 and "leg" not in exc.reason and exc.code not in (
                    "START_OCCUPIED", "GOAL_OCCUPIED", "START_OUTSIDE_MAP", "GOAL_OUTSIDE_MAP"):
                exc.reason = f"leg {len(parts)} of {legs}: {exc.reason}"
            raise
        msg = conv.path_to_msg(np.concatenate(parts), self.frame_id,
                               self.get_clock().now().to_msg())
        self._pub_plan.publish(msg)
        return Outcome(msg, "NONE", "")


def main(args=None) -> int:
    return run(PlannerNode, args, num_threads=6, prog=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
