"""planner_node: anytime OMPL planning on the robot's map, stopped by a meta-reasoner.

Translation only: messages and parameters become calls of ``core.planning`` (the same
``PlanningContext.plan`` that the CLI and dataset generation use), run in a planning worker
process (``core.planning.worker``): OMPL's ``solve()`` holds the GIL of the process it runs in,
and this node's process must stay free to answer DDS traffic on time. A worker that crashes
fails its request with PLANNER_CRASHED; the next request starts a fresh one.

- ``map`` (nav_msgs/OccupancyGrid, reliable + transient-local) or ``map_image``
  (sensor_msgs/Image, mono8/8UC1; resolution and origin from ``map_image.*``) -> the worker's
  PlanningContext for that map, built in the map callback, before any request needs it (a map
  that arrives during a plan is built when that plan has returned). A request arriving while the
  map is built waits for it (``map_wait_time``).
- ``metareason/compute_path_to_pose`` (shaped like nav2_msgs/action/ComputePathToPose: nav2_msgs
  where it is installed, else metareason_msgs): the result carries the path, the planning time
  and Nav2's error code; feedback every decision step; cancel stops the plan; a new goal
  preempts the running plan (whatever asked for it), as Nav2's planner server does.
  ``make_plan`` (nav_msgs/srv/GetPlan, for move_base-style clients) and
  ``metareason/goal_pose`` (start = last ``initialpose`` or the ``start`` parameter) run one
  episode each; a request while another plan runs is answered at once with an empty path and
  code BUSY. Every computed plan is published on ``metareason/plan``.
- Paths: the planner's waypoints made dense (``path_resolution``, default the map's) with the
  planned yaw along them, the last pose exactly the goal pose, all re-checked with the exact
  footprint.
- Managed (lifecycle) node: configure starts the planning worker and the map input (maps are
  built while inactive), activate serves requests, deactivate stops a running plan, cleanup
  releases everything. ``autostart`` (default true) configures and activates at start-up.
- During phase 2 every decision step is published on ``metareason/profile`` as soon as the
  worker's sample arrives (the worker samples inside OMPL's termination condition, so on time;
  this process is idle meanwhile, so it forwards at once); ``metareason/episode`` carries the
  episode's context at request, start (first solution) and end. A stop on ``metareason/stop``
  counts only for the current episode and a step already published.
- Failures: Nav2's code in the action result; for make_plan an empty path; always a warning in
  the log and a ``diagnostics`` status with the code (NO_MAP, INVALID_MAP, WRONG_FRAME,
  START_INVALID / GOAL_INVALID (NaN), START_OUTSIDE_MAP, GOAL_OUTSIDE_MAP, START_OCCUPIED,
  GOAL_OCCUPIED, TIMEOUT (no path in phase1_time), NO_VALID_PATH, BUSY, INVALID_PLANNER,
  PLANNER_CRASHED, CANCELED, INACTIVE).
"""
from __future__ import annotations

import json
import math
import random
import sys
import threading
import time
from dataclasses import dataclass, field

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid, Path
from nav_msgs.srv import GetPlan
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image

from ..core.planning.planner import (ANYTIME_PLANNERS, PlannerSpec, PlanningError, RunConfig,
                                     StopHandle)
from ..core.planning.worker import PlanningWorker, WorkerCrashed
from . import conversions as conv
from . import interfaces
from . import protocol as proto
from ._listener import make_listener
from ._runner import StartupError, destroy_all, run, start_lifecycle
from .map_input import (MAP_PARAMETERS, float_range, grid_workspace, image_workspace, int_range,
                        map_qos, robot_from_values, validate_map_values)

NODE_NAME = "planner_node"
CLOCKS = ("wall", "work")


# name -> (default, description, extra descriptor fields). A default of a Parameter.Type
# declares the parameter without a value (unset until given).
PARAMETERS = {
    "planner": ("RRTstar", "OMPL anytime planner", {
        "additional_constraints": "one of " + ", ".join(ANYTIME_PLANNERS)}),
    "planner_params": ("", "the planner's OMPL parameters as 'key=value' pairs separated by "
                       "spaces or commas, e.g. 'range=100 goal_bias=0.05' (RRT* family "
                       "default: range = 0.2 x the map's larger side)", {}),
    "running_time": (1.0, "seconds of phase 2 (improvement after the first solution)",
                     {"floating_point_range": float_range(0.01, 3600.0)}),
    "steps": (200, "decision steps T; the profile has T + 1 samples",
              {"integer_range": int_range(1, 100000)}),
    "phase1_time": (5.0, "seconds allowed to find a first solution (then TIMEOUT)",
                    {"floating_point_range": float_range(0.01, 3600.0)}),
    "goal_tolerance": (0.0, "goal tolerance in OMPL's SE(2) distance (m + 0.5 x rad) where a "
                       "path may end before its last stretch to the exact goal pose; 0: "
                       "min(1, 2 map cells)", {"floating_point_range": float_range(0.0, 1e6)}),
    "path_resolution": (0.0, "metres between consecutive poses of a returned path; 0: the "
                        "map's resolution", {"floating_point_range": float_range(0.0, 1e6)}),
    "autostart": (True, "configure and activate at start-up; false: wait for a lifecycle "
                  "manager (nav2_lifecycle_manager, bond off)", {"read_only": True}),
    "clock": ("wall", "wall: steady clock; work: planner work (repeatable with a seed)",
              {"additional_constraints": "wall or work"}),
    "seed": (-1, "OMPL random seed; -1: not seeded",
             {"integer_range": int_range(-1, 2**31 - 1)}),
    "start": (Parameter.Type.DOUBLE_ARRAY, "[x, y, yaw] start for goal_pose requests when no "
              "initialpose has been received (unset by default)", {}),
    "map_wait_time": (30.0, "seconds a request waits for a map that is being built",
                      {"floating_point_range": float_range(0.0, 3600.0)}),
    "timing_log": ("", "if set, append one JSON line of step timings per episode to this file "
                   "(used by `metareason bench ros`)", {}),
    **MAP_PARAMETERS,
}


def parse_planner_params(text: str) -> dict:
    out = {}
    for item in text.replace(",", " ").split():
        if "=" not in item:
            raise ValueError(f"planner_params: expected key=value, got {item!r}")
        k, v = item.split("=", 1)
        if not k.strip() or not v.strip():
            raise ValueError(f"planner_params: expected key=value, got {item!r}")
        out[k.strip()] = v.strip()
    return out


_DUMMY_SI = None


def check_planner(name: str, params: dict) -> None:
    """Raise ValueError if OMPL's planner ``name`` does not take these parameters."""
    global _DUMMY_SI
    from ..core.planning._ompl import ob, og

    spec = PlannerSpec(name, params)  # raises PlanningError (a ValueError) for a bad name
    if _DUMMY_SI is None:
        space = ob.SE2StateSpace()
        bounds = ob.RealVectorBounds(2)
        bounds.setLow(0.0)
        bounds.setHigh(1.0)
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(ob.StateValidityCheckerFn(lambda s: True))
        si.setup()
        _DUMMY_SI = (space, si)
    pl = getattr(og, name)(_DUMMY_SI[1])
    ps = pl.params()
    for key, value in spec.params.items():
        if not ps.hasParam(key):
            raise ValueError(f"planner_params: {name} has no parameter {key!r}; it has "
                             f"{', '.join(sorted(ps.getParams().keys()))}")
        if not ps.setParam(key, str(value)):
            raise ValueError(f"planner_params: {name} rejects {key}={value}")


def validate(values: dict) -> str | None:
    """The reason a full set of parameter values is invalid, or None."""
    try:
        if values["planner"] not in ANYTIME_PLANNERS:
            return (f"planner: {values['planner']!r} is not one of "
                    f"{', '.join(ANYTIME_PLANNERS)}")
        check_planner(values["planner"], parse_planner_params(values["planner_params"]))
    except (ValueError, PlanningError) as exc:
        return str(exc)
    if values["clock"] not in CLOCKS:
        return f"clock: must be wall or work, got {values['clock']!r}"
    start = values.get("start")
    if start is not None and (len(start) != 3 or not all(math.isfinite(v) for v in start)):
        return f"start: expected three finite numbers [x, y, yaw], got {list(start)}"
    return validate_map_values(values)


PREEMPT_WAIT_S = 10.0  # a preempted plan answers within ms; this bounds a hung worker


@dataclass
class _Outcome:
    """What a request produced: the path (empty on failure) and the code (NONE or a failure)."""

    path: Path
    code: str
    reason: str


class PlanFailure(Exception):
    def __init__(self, code: str, reason: str):
        super().__init__(f"{code}: {reason}")
        self.code, self.reason = code, reason


@dataclass
class _Episode:
    id: int
    steps: int
    running_time: float
    t_request: float
    stop: StopHandle = field(default_factory=StopHandle)
    t_first: float = math.nan
    last_step: int = -1
    pub_times: list = field(default_factory=list)
    rtt: list = field(default_factory=list)
    decisions: int = 0
    decision_step: int | None = None
    stop_received_at: float = math.nan
    done: bool = False
    metareasoner: bool = False

    def __post_init__(self):
        self.pub_times = [math.nan] * (self.steps + 1)
        self.rtt = [math.nan] * (self.steps + 1)


@dataclass
class _MapState:
    status: str = "none"  # none | building | ready | invalid
    workspace: object = None  # the map's Workspace (kept to rebuild a crashed worker)
    error: str = ""
    stamp: float = 0.0
    size: str = ""
    generation: int = 0


class PlannerNode(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, description, extra) in PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                name=name, description=description, **extra))
        reason = validate(self._values())
        if reason:
            raise StartupError(f"invalid parameter: {reason}")
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.frame_id = self.get_parameter("frame_id").value
        self.robot = robot_from_values(self._values())
        self._fmt = proto.resolve_format(self.get_parameter("message_format").value)
        self._active = False
        self._worker = None
        self._worker_lock = threading.Lock()
        self._map_cond = threading.Condition()
        self._map = _MapState()
        self._busy_lock = threading.Lock()
        self._busy_cond = threading.Condition(self._busy_lock)
        self._busy = False
        self._episode: _Episode | None = None
        self._episode_base = random.SystemRandom().getrandbits(31) << 20
        self._episode_count = 0
        self._request_count = 0
        self._initial_pose: PoseStamped | None = None
        self._warned_no_metareasoner = False
        self._stale_decisions = 0
        self._future_decisions = 0
        self._shutting_down = False
        self._entities = []  # (destroy function, entity) made at configure
        self._listener = self._listener_node = None
        self._action = None
        self._goal = None  # the action goal being executed
        self._preempted = set()  # goal ids stopped by a newer goal
        self._action_type, self._action_source = interfaces.compute_path_to_pose()
        self._build_lock = threading.Lock()
        self._pub_diag = self.create_publisher(DiagnosticArray, proto.TOPIC_DIAGNOSTICS,
                                               proto.DIAGNOSTICS_QOS)
        self.create_timer(1.0, self._diag_state)  # the node's state for aggregators
        start_lifecycle(self, self.get_parameter("autostart").value)

    # ------------------------------------------------------------------ lifecycle
    configure_error = ""

    def on_configure(self, state) -> TransitionCallbackReturn:
        """Start the planning worker and the map input: maps are built while inactive."""
        try:
            self._worker = PlanningWorker(self.robot)  # starts now: its imports overlap ours
        except Exception as exc:  # noqa: BLE001 - reported as a failed transition
            self.configure_error = f"the planning worker did not start: {exc}"
            if not self.get_parameter("autostart").value:  # else the exit line says it
                self.get_logger().error(self.configure_error)
            return TransitionCallbackReturn.FAILURE
        values = self._values()
        plan_group = ReentrantCallbackGroup()  # requests: a second one gets BUSY or preempts
        stop_group = MutuallyExclusiveCallbackGroup()  # decisions, while solve() runs
        # Map builds run one at a time, in arrival order, under _build_lock rather than in one
        # mutually exclusive callback group: a multi-threaded executor can leave a message of a
        # busy group untaken until some later wake-up (rclcpp#832, #2012 describe the same
        # mechanism); seen here as a map_image delivered 66 s late right after a map callback.
        map_group = MutuallyExclusiveCallbackGroup()  # each topic in order, its own group
        image_group = MutuallyExclusiveCallbackGroup()
        pub, sub = self.create_publisher, self.create_subscription
        self._pub_profile = pub(proto.profile_type(self._fmt), proto.TOPIC_PROFILE,
                                proto.PROFILE_QOS)
        self._pub_episode = pub(DiagnosticStatus, proto.TOPIC_EPISODE, proto.EPISODE_QOS)
        self._pub_plan = pub(Path, proto.TOPIC_PLAN, proto.PLAN_QOS)
        made = [(self.destroy_publisher, p) for p in (self._pub_profile, self._pub_episode,
                                                      self._pub_plan)]
        qos = map_qos(values)
        made.append((self.destroy_subscription, sub(OccupancyGrid, proto.TOPIC_MAP,
                                                    self._on_map, qos,
                                                    callback_group=map_group)))
        made.append((self.destroy_subscription, sub(Image, proto.TOPIC_MAP_IMAGE,
                                                    self._on_map_image, qos,
                                                    callback_group=image_group)))
        # Decisions: a thread of their own that runs while solve() holds the GIL (_listener.py);
        # an executor subscription in its own callback group where that is not possible.
        dtype = proto.decision_type(self._fmt)
        self._listener, self._listener_node = make_listener(
            self, dtype, proto.TOPIC_STOP, proto.STOP_QOS, self._on_decision)
        if self._listener is None:
            made.append((self.destroy_subscription, sub(dtype, proto.TOPIC_STOP,
                                                        self._on_decision, proto.STOP_QOS,
                                                        callback_group=stop_group)))
        made.append((self.destroy_subscription, sub(PoseStamped, proto.TOPIC_GOAL,
                                                    self._on_goal, proto.GOAL_QOS,
                                                    callback_group=plan_group)))
        made.append((self.destroy_subscription, sub(PoseWithCovarianceStamped,
                                                    proto.TOPIC_INITIAL_POSE,
                                                    self._on_initial_pose, proto.GOAL_QOS)))
        made.append((self.destroy_service, self.create_service(
            GetPlan, proto.SERVICE_MAKE_PLAN, self._on_make_plan, callback_group=plan_group)))
        if self._action_type is not None:
            self._action = ActionServer(
                self, self._action_type, proto.ACTION_COMPUTE_PATH, self._execute_goal,
                goal_callback=self._on_goal_request, cancel_callback=self._on_cancel,
                handle_accepted_callback=self._on_goal_accepted, callback_group=plan_group)
        else:
            self.get_logger().warning(
                f"no action '{proto.ACTION_COMPUTE_PATH}': neither nav2_msgs nor metareason_msgs "
                "is built here (bash scripts/dev.sh builds metareason_msgs); make_plan serves")
        self._entities = made
        self.get_logger().info(
            f"configured: waiting for a map on '{proto.TOPIC_MAP}' or '{proto.TOPIC_MAP_IMAGE}'; "
            f"planner {self.get_parameter('planner').value}, running time "
            f"{self.get_parameter('running_time').value:g} s, T = "
            f"{self.get_parameter('steps').value}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self._active = True
        self.get_logger().info(
            "ready: serving " + ", ".join(
                x for x in (self._action and f"'{proto.ACTION_COMPUTE_PATH}'",
                            f"'{proto.SERVICE_MAKE_PLAN}'", f"'{proto.TOPIC_GOAL}'") if x))
        self._diag_state()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self._active = False
        self._stop_running("deactivated")
        self._diag_state()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._release()
        with self._map_cond:
            self._map = _MapState(generation=self._map.generation + 1)
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self.before_exit()
        return TransitionCallbackReturn.SUCCESS

    def _stop_running(self, reason: str, wait: float = 5.0) -> None:
        """Stop the plan in progress (if any) and wait until it has answered."""
        ep = self._episode
        if ep is not None:
            ep.stop.stop(reason)
        with self._busy_cond:
            self._busy_cond.wait_for(lambda: not self._busy, wait)

    def _release(self) -> None:
        self._active = False
        self._stop_running("shutdown")
        if self._action is not None:
            self._action.destroy()
            self._action = None
        self._entities = destroy_all(self._entities)
        if self._listener is not None:
            self._listener.close()
            self._listener_node.destroy_node()
            self._listener = self._listener_node = None
        with self._worker_lock:
            if self._worker is not None:
                self._worker.close()
                self._worker = None

    # ------------------------------------------------------------------ parameters
    def _values(self, overrides=None) -> dict:
        out = {}
        for name in PARAMETERS:
            p = self.get_parameter_or(name, None)
            out[name] = None if p is None or p.type_ == Parameter.Type.NOT_SET else p.value
        for p in overrides or ():
            out[p.name] = None if p.type_ == Parameter.Type.NOT_SET else p.value
        return out

    def _on_set_parameters(self, params) -> SetParametersResult:
        reason = validate(self._values(params))
        if reason:
            self.get_logger().warning(f"parameter change rejected: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _run_config(self, state: "_MapState", planner_id: str = "") -> tuple[PlannerSpec,
                                                                               RunConfig]:
        """The planner and run for a request on ``state``'s map; defaults that depend on the
        map (goal tolerance, path resolution; the range: ``planner.default_params``) are scaled
        to it."""
        v = self._values()
        seed = v["seed"] if v["seed"] >= 0 else None
        name = planner_id or v["planner"]
        if name not in ANYTIME_PLANNERS:
            raise PlanningError("INVALID_PLANNER", f"planner_id: {name!r} is not one of "
                                f"{', '.join(ANYTIME_PLANNERS)} (or empty for the planner "
                                "parameter's)")
        params = parse_planner_params(v["planner_params"]) if name == v["planner"] else {}
        ws = state.workspace
        tolerance = v["goal_tolerance"] or min(1.0, 2.0 * ws.resolution)
        return (PlannerSpec(name, params),
                RunConfig(running_time=v["running_time"], steps=v["steps"],
                          phase1_time=v["phase1_time"], goal_tolerance=tolerance,
                          seed=seed, clock=v["clock"],
                          path_resolution=v["path_resolution"] or ws.resolution,
                          exact_goal=True))

    # ------------------------------------------------------------------ diagnostics
    def _diag(self, task: str, level, message: str, values: dict) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=level, name=f"{self.get_name()}: {task}", message=message,
                              hardware_id="metareason_ros")
        st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        arr.status = [st]
        self._pub_diag.publish(arr)

    def _diag_state(self) -> None:
        """Every second: the lifecycle state, the map and the planner, under the node's name."""
        if self._shutting_down:
            return
        state = "active" if self._active else ("inactive" if self._entities else
                                               "unconfigured")
        m = self._map
        level = DiagnosticStatus.OK if state == "active" and m.status == "ready" else \
            DiagnosticStatus.WARN
        try:
            self._diag("state", level, f"{state}, map {m.status}",
                       {"state": state, "map": m.status, "map_size": m.size,
                        "busy": self._busy, "episodes": self._episode_count,
                        "planner": self.get_parameter("planner").value,
                        "action": proto.ACTION_COMPUTE_PATH if self._action else "",
                        "action_type": self._action_source or ""})
        except Exception:  # noqa: BLE001 - publisher destroyed at cleanup
            pass

    # ------------------------------------------------------------------ maps
    def _set_map_invalid(self, reason: str, stamp: float) -> None:
        with self._map_cond:
            self._map.generation += 1
            self._map = _MapState("invalid", None, reason, stamp, "", self._map.generation)
            self._map_cond.notify_all()
        self.get_logger().error(f"map rejected: {reason}")
        self._diag("map", DiagnosticStatus.ERROR, f"INVALID_MAP: {reason}",
                   {"code": "INVALID_MAP", "reason": reason})

    def _on_map(self, msg: OccupancyGrid) -> None:
        self._on_any_map(msg, grid_workspace, proto.TOPIC_MAP)

    def _on_map_image(self, msg: Image) -> None:
        self._on_any_map(msg, image_workspace, proto.TOPIC_MAP_IMAGE)

    def _on_any_map(self, msg, to_workspace, source: str) -> None:
        stamp = conv.stamp_to_float(msg.header.stamp)
        try:
            ws = to_workspace(msg, self._values())
        except conv.ConversionError as exc:
            self._set_map_invalid(str(exc), stamp)
            return
        self._build(ws, stamp, source)

    def _build(self, ws, stamp: float, source: str) -> None:
        with self._build_lock:
            self._build_locked(ws, stamp, source)

    def _build_locked(self, ws, stamp: float, source: str) -> None:
        size = f"{ws.width}x{ws.height}@{ws.resolution:g}"
        with self._map_cond:
            self._map.generation += 1
            gen = self._map.generation
            self._map = _MapState("building", None, "", stamp, size, gen)
        t0 = time.monotonic()
        try:
            self._live_worker().build(ws)
        except WorkerCrashed as exc:
            self._set_map_invalid(f"{source}: the planning worker failed while building the "
                                  f"collision structures: {exc.message}", stamp)
            return
        except Exception as exc:  # noqa: BLE001 - any other failure is the map's
            self._set_map_invalid(f"{source}: collision structures failed: {exc}", stamp)
            return
        seconds = time.monotonic() - t0
        with self._map_cond:
            if self._map.generation != gen:
                return  # superseded meanwhile
            self._map = _MapState("ready", ws, "", stamp, size, gen)
            self._map_cond.notify_all()
        self.get_logger().info(f"map from '{source}' ready: {ws.width} x {ws.height} cells of "
                               f"{ws.resolution:g} m, collision structures in {seconds:.2f} s")
        self._diag("map", DiagnosticStatus.OK, f"ready: {size} from {source}",
                   {"source": source, "size": size, "stamp": repr(stamp),
                    "build_s": f"{seconds:.3f}"})

    def _live_worker(self) -> PlanningWorker:
        """The planning worker, started afresh if the last one died."""
        with self._worker_lock:
            if self._worker is None:
                raise WorkerCrashed("the node is not configured")
            if not self._worker.alive:
                self.get_logger().error(f"planning worker (pid {self._worker.pid}) is gone; "
                                        "starting a new one")
                self._worker.close()
                self._worker = PlanningWorker(self.robot)
            return self._worker

    def _ready_worker(self, state: _MapState) -> PlanningWorker:
        """A worker that holds ``state``'s map (rebuilt there if the worker was restarted)."""
        worker = self._worker
        if worker is not None and worker.alive:
            return worker
        worker = self._live_worker()
        t0 = time.monotonic()
        worker.build(state.workspace)
        self.get_logger().info(f"map rebuilt in the new planning worker in "
                               f"{time.monotonic() - t0:.2f} s")
        return worker

    def _wait_map(self) -> _MapState:
        timeout = self.get_parameter("map_wait_time").value
        with self._map_cond:
            self._map_cond.wait_for(lambda: self._map.status != "building", timeout)
            state = self._map
        if state.status == "ready":
            return state
        if state.status == "invalid":
            raise PlanFailure("INVALID_MAP", f"the last map was rejected: {state.error}")
        if state.status == "building":
            raise PlanFailure("NO_MAP", f"the map is still being built after {timeout:g} s")
        raise PlanFailure("NO_MAP", f"no map received yet on '{proto.TOPIC_MAP}' or "
                                    f"'{proto.TOPIC_MAP_IMAGE}'")

    # ------------------------------------------------------------------ requests
    def _on_make_plan(self, request, response):
        response.plan = self._handle(request.start, request.goal, "make_plan").path
        return response

    def _on_initial_pose(self, msg: PoseWithCovarianceStamped) -> None:
        ps = PoseStamped()
        ps.header = msg.header
        ps.pose = msg.pose.pose
        self._initial_pose = ps

    def _robot_pose(self) -> PoseStamped | None:
        """Where the robot is, for requests without a start: the last initialpose, else the
        ``start`` parameter (this node reads no TF)."""
        start = self._initial_pose
        if start is None:
            p = self.get_parameter_or("start", None)
            if p is not None and p.type_ != Parameter.Type.NOT_SET:
                x, y, yaw = p.value
                start = conv.pose_stamped(x, y, yaw, self.frame_id)
        return start

    def _on_goal(self, msg: PoseStamped) -> None:
        start = self._robot_pose()
        if start is None:
            self._fail("START_INVALID", "no start for goal_pose: publish initialpose "
                       "(RViz '2D Pose Estimate') or set the start parameter", "goal_pose",
                       self._next_request())
            return
        self._handle(start, msg, "goal_pose")

    def _next_request(self) -> int:
        self._request_count += 1
        return self._request_count

    def _empty_path(self) -> Path:
        p = Path()
        p.header.frame_id = self.frame_id
        p.header.stamp = self.get_clock().now().to_msg()
        return p

    def _fail(self, code: str, reason: str, source: str, request_id: int,
              episode_id: int | None = None) -> "_Outcome":
        self.get_logger().warning(f"{source} request {request_id} failed: {code}: {reason}")
        values = {"code": code, "reason": reason, "request_id": request_id, "source": source}
        if episode_id is not None:
            values["episode_id"] = episode_id
        level = DiagnosticStatus.WARN if code == "BUSY" else DiagnosticStatus.ERROR
        self._diag(source, level, f"{code}: {reason}", values)
        return _Outcome(self._empty_path(), code, reason)

    def _handle(self, start_msg: PoseStamped, goal_msg: PoseStamped, source: str, *,
                planner_id: str = "", preempt: bool = False, feedback=None) -> "_Outcome":
        """One request, start to answer: checks, the episode, and the plan published.

        ``preempt``: stop a plan in progress and run this one after it (an action goal);
        otherwise a request while another runs is answered BUSY."""
        rid = self._next_request()
        if not self._active:
            return self._fail("INACTIVE", "the node is not active (lifecycle state: activate "
                              "it, or start it with autostart true)", source, rid)
        try:
            poses = []
            for which, ps in (("start", start_msg), ("goal", goal_msg)):
                fid = ps.header.frame_id
                if fid and fid != self.frame_id:
                    raise PlanFailure("WRONG_FRAME", f"{which} is in frame {fid!r}, expected "
                                      f"{self.frame_id!r} (transform it first)")
                pose = conv.pose_to_xyyaw(ps)
                if not all(math.isfinite(v) for v in pose):
                    raise PlanFailure(f"{which.upper()}_INVALID", f"{which} pose has NaN or "
                                      f"infinity, or its orientation is not a rotation: "
                                      f"{tuple(round(v, 4) for v in pose)}")
                poses.append(pose)
        except PlanFailure as exc:
            return self._fail(exc.code, exc.reason, source, rid)
        with self._busy_cond:
            if preempt and self._busy and not self._shutting_down:
                ep = self._episode
                if ep is not None:
                    ep.stop.stop("preempted")
                self._busy_cond.wait_for(lambda: not self._busy or self._shutting_down,
                                         PREEMPT_WAIT_S)
            shutting_down = self._shutting_down
            busy = self._busy
            if not (busy or shutting_down):
                self._busy = True
        if shutting_down:
            return self._fail("CANCELED", "the node is shutting down", source, rid)
        if busy:
            return self._fail("BUSY", "another plan is running; one plan at a time (retry "
                              "when it has returned)", source, rid)
        try:
            state = self._wait_map()
            try:
                worker = self._ready_worker(state)
                for which, pose in zip(("start", "goal"), poses):
                    worker.check_pose(pose, which)
            except PlanningError as exc:
                raise PlanFailure(exc.code, exc.message) from None
            try:
                spec, cfg = self._run_config(state, planner_id)
            except (PlanningError, ValueError) as exc:
                raise PlanFailure("INVALID_PLANNER", str(exc)) from None
            path = self._episode_run(worker, state, poses[0], poses[1], spec, cfg, source, rid,
                                     feedback)
            self._pub_plan.publish(path)
            return _Outcome(path, "NONE", "")
        except PlanFailure as exc:
            return self._fail(exc.code, exc.reason, source, rid)
        finally:
            with self._busy_cond:
                self._busy = False
                self._busy_cond.notify_all()

    # ------------------------------------------------------------------ the action
    def _on_goal_request(self, goal_request) -> GoalResponse:
        if not self._active or self._shutting_down:
            self.get_logger().warning(f"{proto.ACTION_COMPUTE_PATH}: goal rejected, the node "
                                      "is not active")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_goal_accepted(self, goal_handle) -> None:
        """A new goal preempts the one being executed (Nav2's planner server does the same)."""
        old = self._goal
        if old is not None and old.is_active:
            self._preempted.add(bytes(old.goal_id.uuid))
            ep = self._episode
            if ep is not None:
                ep.stop.stop("preempted")
        goal_handle.execute()

    def _on_cancel(self, goal_handle) -> CancelResponse:
        if self._goal is goal_handle:
            ep = self._episode
            if ep is not None:
                ep.stop.stop("canceled")
        return CancelResponse.ACCEPT

    def _execute_goal(self, goal_handle):
        t0 = time.monotonic()
        self._goal = goal_handle
        req = goal_handle.request
        result = self._action_type.Result()
        fb_type = self._action_type.Feedback
        has_feedback = hasattr(fb_type(), "best_cost")

        def feedback(step, steps, cost):
            if has_feedback:
                fb = fb_type()
                fb.step, fb.steps, fb.best_cost = int(step), int(steps), float(cost)
                fb.elapsed_s = time.monotonic() - t0
                goal_handle.publish_feedback(fb)

        try:
            start = req.start if req.use_start else self._robot_pose()
            if start is None:
                rid = self._next_request()
                out = self._fail("TF_ERROR", "use_start is false and the robot's pose is not "
                                 "known: publish initialpose or set the start parameter "
                                 "(this node reads no TF)", proto.ACTION_COMPUTE_PATH, rid)
            else:
                out = self._handle(start, req.goal, proto.ACTION_COMPUTE_PATH,
                                   planner_id=req.planner_id, preempt=True,
                                   feedback=feedback if has_feedback else None)
        finally:
            if self._goal is goal_handle:
                self._goal = None
        result.path = out.path
        seconds = time.monotonic() - t0
        result.planning_time = Duration(sec=int(seconds), nanosec=int((seconds % 1) * 1e9))
        result.error_code = interfaces.nav2_error_code(out.code)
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

    # ------------------------------------------------------------------ one episode
    def _metareasoner_present(self) -> bool:
        # count_publishers expands but does not remap: resolve as the subscription did
        present = self.count_publishers(self.resolve_topic_name(proto.TOPIC_STOP)) > 0
        if present:
            self._warned_no_metareasoner = False
        elif not self._warned_no_metareasoner:
            self._warned_no_metareasoner = True
            self.get_logger().warning(
                f"no meta-reasoner: nobody publishes on '{proto.TOPIC_STOP}'; planning to the "
                "full running time (start metareasoner_node to stop earlier)")
        return present

    def _episode_run(self, worker: PlanningWorker, state: _MapState, start, goal,
                     spec: PlannerSpec, cfg: RunConfig, source: str, rid: int,
                     feedback=None) -> Path:
        self._episode_count += 1
        ep = _Episode(self._episode_base + self._episode_count, cfg.steps, cfg.running_time,
                      time.monotonic())
        info = {"episode_id": ep.id, "source": source, "planner": spec.name,
                "planner_params": " ".join(f"{k}={v}" for k, v in spec.params.items()),
                "steps": cfg.steps, "running_time_s": cfg.running_time,
                "phase1_time_s": cfg.phase1_time, "start": start, "goal": goal,
                "frame_id": self.frame_id, "map_stamp": state.stamp, "map_size": state.size}
        ep.metareasoner = self._metareasoner_present()
        self._episode = ep
        self._pub_episode.publish(proto.episode_msg("request", info))
        pub_profile = self._pub_profile.publish
        profile_msg = proto.profile_msg
        first = {"cost": math.nan}

        def on_first_solution(cost):
            ep.t_first = time.monotonic()
            first["cost"] = cost
            info.update(first_cost=float(cost), first_solution_s=ep.t_first - ep.t_request)
            self._pub_episode.publish(proto.episode_msg("start", info))

        fmt, frame, clock = self._fmt, self.frame_id, self.get_clock()

        def on_sample(step, t, cost):
            ep.last_step = step
            ep.pub_times[step] = time.monotonic()
            pub_profile(profile_msg(ep.id, step, ep.steps, t, cost, first["cost"],
                                    ep.running_time, fmt,
                                    clock.now().to_msg() if fmt == "typed" else None, frame))
            if feedback is not None:
                feedback(step, ep.steps, cost)
            return False

        self.get_logger().info(
            f"episode {ep.id} ({source} request {rid}): {spec.name} from "
            f"({start[0]:.2f}, {start[1]:.2f}, {start[2]:.2f}) to ({goal[0]:.2f}, "
            f"{goal[1]:.2f}, {goal[2]:.2f}), running time {cfg.running_time:g} s, "
            f"T = {cfg.steps}")
        try:
            res = worker.plan(start, goal, spec, cfg, stop=ep.stop, on_sample=on_sample,
                              on_first_solution=on_first_solution)
        except PlanningError as exc:
            ep.done = True
            self._episode = None
            info.update(status="failed", stop_reason=exc.code)
            self._pub_episode.publish(proto.episode_msg("end", info, DiagnosticStatus.ERROR))
            code = "INVALID_PLANNER" if exc.code.endswith(("PLANNER", "PLANNER_PARAM")) \
                else exc.code
            raise PlanFailure(code, exc.message) from None
        finally:
            ep.done = True
            self._episode = None
        prof = res.profile
        reason = res.stop_reason
        if reason == "metareasoner" and ep.decision_step is None:
            reason = "stopped"
        info.update(status=res.status, stop_reason=reason, decisions=ep.decisions,
                    planning_time_s=res.seconds)
        if ep.decision_step is not None:
            info["decision_step"] = ep.decision_step
        if prof is not None:
            info.update(stop_step=int(prof.stop_step), final_cost=float(prof.final_cost))
            if math.isfinite(ep.t_first) and math.isfinite(res.solve_returned_at):
                info["phase2_time_s"] = max(0.0, res.solve_returned_at - ep.t_first)
        if res.status == "solved":
            path_msg = conv.path_to_msg(res.path, self.frame_id,
                                        self.get_clock().now().to_msg())
            info["path_length_m"] = conv.path_length(res.path)
            if res.path is not None and len(res.path):
                info["final_cost"] = float(res.cost)
        else:
            path_msg = None
        t_response = time.monotonic()
        level = DiagnosticStatus.OK if res.status == "solved" else DiagnosticStatus.ERROR
        self._pub_episode.publish(proto.episode_msg("end", info, level))
        if ep.metareasoner and prof is not None and ep.decisions < ep.last_step + 1 - 2 and \
                reason != "metareasoner":
            self.get_logger().warning(
                f"episode {ep.id}: the meta-reasoner answered {ep.decisions} of "
                f"{ep.last_step + 1} steps (did it stop or lag?)")
        self._write_timing(ep, info, t_response)
        if path_msg is None:
            if reason in ("phase1_timeout",):
                raise PlanFailure("TIMEOUT", f"no path found within phase1_time = "
                                  f"{cfg.phase1_time:g} s")
            if reason == "no_route":
                raise PlanFailure("NO_VALID_PATH", "no path exists: the goal is not connected "
                                  "to the start through space the robot fits in")
            if reason == "goal_unreachable":
                raise PlanFailure("NO_VALID_PATH", "the path reaches the goal region but the "
                                  "last stretch to the exact goal pose collides")
            if reason in ("stopped_in_phase1", "shutdown", "canceled", "preempted",
                          "deactivated"):
                raise PlanFailure("CANCELED", f"planning was stopped before a first solution "
                                  f"({reason})")
            raise PlanFailure("NO_VALID_PATH", f"no verified path ({reason})")
        msg = (f"episode {ep.id}: {res.status}, stop {reason} at step "
               f"{info.get('stop_step')}/{cfg.steps}, cost {info.get('first_cost', math.nan):.2f}"
               f" -> {res.cost:.2f}, path {info['path_length_m']:.1f} m, "
               f"{res.seconds:.3f} s")
        self.get_logger().info(msg)
        self._diag(source, DiagnosticStatus.OK, msg,
                   {"code": "NONE", "request_id": rid, "episode_id": ep.id, "source": source,
                    "stop_reason": reason, "stop_step": info.get("stop_step"),
                    "cost": res.cost})
        return path_msg

    def _write_timing(self, ep: _Episode, info: dict, t_response: float) -> None:
        path = self.get_parameter("timing_log").value
        if not path or not math.isfinite(ep.t_first):
            return
        dt = ep.running_time / ep.steps
        n = ep.last_step + 1
        record = {
            "episode_id": ep.id, "steps": ep.steps, "running_time": ep.running_time,
            "t_first_monotonic": ep.t_first,
            "published": n, "stop_reason": info.get("stop_reason"),
            "stop_step": info.get("stop_step"), "decision_step": ep.decision_step,
            "lateness_ms": [round((ep.pub_times[i] - (ep.t_first + i * dt)) * 1e3, 4)
                            for i in range(n)],
            "rtt_ms": [None if not math.isfinite(r) else round(r * 1e3, 4) for r in ep.rtt[:n]],
            "stop_to_response_ms": (round((t_response - ep.stop_received_at) * 1e3, 4)
                                    if math.isfinite(ep.stop_received_at) else None),
        }

        def write():
            with open(path, "a", encoding="utf-8") as f:
                f.write(json.dumps(record) + "\n")

        threading.Thread(target=write, daemon=True).start()

    # ------------------------------------------------------------------ decisions
    def _on_decision(self, msg) -> None:  # a typed Decision or the arrays layout
        t = time.monotonic()
        try:
            d = proto.parse_decision(msg)
        except ValueError as exc:
            self.get_logger().warning(f"ignored a malformed decision: {exc}")
            return
        ep = self._episode
        if ep is None or ep.done or d.episode_id != ep.id:
            self._stale_decisions += 1
            self.get_logger().debug(f"ignored a decision for episode {d.episode_id} step "
                                    f"{d.step}: not the current episode")
            return
        if d.step < 0 or d.step > ep.last_step:
            self._future_decisions += 1
            self.get_logger().warning(
                f"ignored a decision for step {d.step} of episode {ep.id}: only steps "
                f"0..{ep.last_step} have been published")
            return
        if math.isfinite(ep.rtt[d.step]):
            return  # a duplicate: the first decision for a step counts
        ep.rtt[d.step] = t - ep.pub_times[d.step]
        ep.decisions += 1
        if d.stop and not ep.stop.is_set():
            ep.decision_step = d.step
            ep.stop_received_at = t
            ep.stop.stop("metareasoner")

    # ------------------------------------------------------------------ shutdown
    def before_exit(self) -> None:
        """SIGINT/SIGTERM or the shutdown transition: stop a plan in progress (it answers with
        what it has), then release the worker and every entity."""
        with self._busy_cond:
            if self._shutting_down:
                return
            self._shutting_down = True
            self._busy_cond.notify_all()  # a request waiting to preempt gives up
        self._release()  # stops the plan in progress and waits for its answer
        self.get_logger().info("shutting down")


def main(args=None) -> int:
    return run(PlannerNode, args, num_threads=6, prog=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
