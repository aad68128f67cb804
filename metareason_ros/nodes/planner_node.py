"""planner_node: anytime OMPL planning on the robot's map, stopped by a meta-reasoner.

Translation only: messages and parameters become calls of ``core.planning`` (the same
``PlanningContext.plan`` that the CLI and dataset generation use), run in a planning worker
process (``core.planning_worker``): OMPL's ``solve()`` holds the GIL of the process it runs in,
and this node's process must stay free to answer DDS traffic on time. A worker that crashes
fails its request with PLANNER_CRASHED; the next request starts a fresh one.

- ``map`` (nav_msgs/OccupancyGrid, reliable + transient-local) or ``map_image``
  (sensor_msgs/Image, mono8/8UC1; resolution and origin from ``map_image.*``) -> the worker's
  PlanningContext for that map, built in the map callback, before any request needs it (a map
  that arrives during a plan is built when that plan has returned). A request arriving while the
  map is built waits for it (``map_wait_time``).
- ``make_plan`` (nav_msgs/srv/GetPlan) and ``goal_pose`` (start = last ``initialpose`` or the
  ``start`` parameter; result on ``plan``) run one episode each, one at a time: a request while
  another runs is answered at once with an empty path and code BUSY.
- During phase 2 every decision step is published on ``metareason/profile`` as soon as the
  worker's sample arrives (the worker samples inside OMPL's termination condition, so on time;
  this process is idle meanwhile, so it forwards at once); ``metareason/episode`` carries the
  episode's context at request, start (first solution) and end. A stop on ``metareason/stop``
  counts only for the current episode and a step already published.
- Failures: an empty path, a warning in the log and a ``diagnostics`` status with the code
  (NO_MAP, INVALID_MAP, WRONG_FRAME, START_INVALID / GOAL_INVALID (NaN), START_OUTSIDE_MAP,
  GOAL_OUTSIDE_MAP, START_OCCUPIED, GOAL_OCCUPIED, TIMEOUT (no path in phase1_time),
  NO_VALID_PATH, BUSY, INVALID_PLANNER, PLANNER_CRASHED, CANCELED).
"""
from __future__ import annotations

import json
import math
import random
import sys
import threading
import time
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid, Path
from nav_msgs.srv import GetPlan
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray

from ..core.planning import ANYTIME_PLANNERS, PlannerSpec, PlanningError, RunConfig, StopHandle
from ..core.planning_worker import PlanningWorker, WorkerCrashed
from ..core.robot import L_SHAPE, FootprintError, Robot
from . import conversions as conv
from . import protocol as proto
from ._listener import make_listener
from ._runner import StartupError, run
from .map_input import (MAP_PARAMETERS, float_range, grid_workspace, image_workspace, int_range,
                        validate_map_values)

NODE_NAME = "planner_node"
CLOCKS = ("wall", "work")


# name -> (default, description, extra descriptor fields). A default of a Parameter.Type
# declares the parameter without a value (unset until given).
PARAMETERS = {
    "planner": ("RRTstar", "OMPL anytime planner", {
        "additional_constraints": "one of " + ", ".join(ANYTIME_PLANNERS)}),
    "planner_params": ("", "the planner's OMPL parameters as 'key=value' pairs separated by "
                       "spaces or commas, e.g. 'range=100 goal_bias=0.05' (RRT* family "
                       "default range=100)", {}),
    "running_time": (1.0, "seconds of phase 2 (improvement after the first solution)",
                     {"floating_point_range": float_range(0.01, 3600.0)}),
    "steps": (200, "decision steps T; the profile has T + 1 samples",
              {"integer_range": int_range(1, 100000)}),
    "phase1_time": (5.0, "seconds allowed to find a first solution (then TIMEOUT)",
                    {"floating_point_range": float_range(0.01, 3600.0)}),
    "goal_tolerance": (1.0, "goal tolerance in OMPL's SE(2) distance (m + 0.5 x rad)",
                       {"floating_point_range": float_range(1e-6, 1e6)}),
    "clock": ("wall", "wall: steady clock; work: planner work (repeatable with a seed)",
              {"additional_constraints": "wall or work"}),
    "seed": (-1, "OMPL random seed; -1: not seeded",
             {"integer_range": int_range(-1, 2**31 - 1)}),
    "footprint": ([float(v) for xy in L_SHAPE for v in xy],
                  "robot footprint polygon in the robot frame, flat [x0, y0, x1, y1, ...] "
                  "(metres; default the paper's L shape)",
                  {"read_only": True, "additional_constraints": ">= 3 vertices, simple"}),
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
    from ..core._ompl import ob, og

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
    try:
        Robot.from_flat(values["footprint"] or [])
    except FootprintError as exc:
        return str(exc)
    start = values.get("start")
    if start is not None and (len(start) != 3 or not all(math.isfinite(v) for v in start)):
        return f"start: expected three finite numbers [x, y, yaw], got {list(start)}"
    return validate_map_values(values)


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


class PlannerNode(Node):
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
        self.robot = Robot.from_flat(self.get_parameter("footprint").value)

        self._worker_lock = threading.Lock()
        self._worker = PlanningWorker(self.robot)  # starts now: its imports overlap ours
        self._map_cond = threading.Condition()
        self._map = _MapState()
        self._busy_lock = threading.Lock()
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

        plan_group = ReentrantCallbackGroup()  # make_plan + goal_pose: a second one gets BUSY
        stop_group = MutuallyExclusiveCallbackGroup()  # decisions, while solve() runs
        # Map builds run one at a time, in arrival order, under _build_lock rather than in one
        # mutually exclusive callback group: a multi-threaded executor can leave a message of a
        # busy group untaken until some later wake-up (rclcpp#832, #2012 describe the same
        # mechanism); seen here as a map_image delivered 66 s late right after a map callback.
        self._build_lock = threading.Lock()
        map_group = MutuallyExclusiveCallbackGroup()  # each topic in order, its own group
        image_group = MutuallyExclusiveCallbackGroup()
        self._pub_profile = self.create_publisher(Float64MultiArray, proto.TOPIC_PROFILE,
                                                  proto.PROFILE_QOS)
        self._pub_episode = self.create_publisher(DiagnosticStatus, proto.TOPIC_EPISODE,
                                                  proto.EPISODE_QOS)
        self._pub_plan = self.create_publisher(Path, proto.TOPIC_PLAN, proto.PLAN_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, proto.TOPIC_DIAGNOSTICS,
                                               proto.DIAGNOSTICS_QOS)
        self.create_subscription(OccupancyGrid, proto.TOPIC_MAP, self._on_map, proto.MAP_QOS,
                                 callback_group=map_group)
        self.create_subscription(Image, proto.TOPIC_MAP_IMAGE, self._on_map_image,
                                 proto.MAP_QOS, callback_group=image_group)
        # Decisions: a thread of their own that runs while solve() holds the GIL (_listener.py);
        # an executor subscription in its own callback group where that is not possible.
        self._listener, self._listener_node = make_listener(
            self, Float64MultiArray, proto.TOPIC_STOP, proto.STOP_QOS, self._on_decision)
        if self._listener is None:
            self.create_subscription(Float64MultiArray, proto.TOPIC_STOP, self._on_decision,
                                     proto.STOP_QOS, callback_group=stop_group)
        self.create_subscription(PoseStamped, proto.TOPIC_GOAL, self._on_goal, proto.GOAL_QOS,
                                 callback_group=plan_group)
        self.create_subscription(PoseWithCovarianceStamped, proto.TOPIC_INITIAL_POSE,
                                 self._on_initial_pose, proto.GOAL_QOS)
        self.create_service(GetPlan, proto.SERVICE_MAKE_PLAN, self._on_make_plan,
                            callback_group=plan_group)
        self.get_logger().info(
            f"ready: waiting for a map on '{proto.TOPIC_MAP}' or '{proto.TOPIC_MAP_IMAGE}'; "
            f"planner {self.get_parameter('planner').value}, running time "
            f"{self.get_parameter('running_time').value:g} s, T = "
            f"{self.get_parameter('steps').value}")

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

    def _run_config(self) -> tuple[PlannerSpec, RunConfig]:
        v = self._values()
        seed = v["seed"] if v["seed"] >= 0 else None
        return (PlannerSpec(v["planner"], parse_planner_params(v["planner_params"])),
                RunConfig(running_time=v["running_time"], steps=v["steps"],
                          phase1_time=v["phase1_time"], goal_tolerance=v["goal_tolerance"],
                          seed=seed, clock=v["clock"]))

    # ------------------------------------------------------------------ diagnostics
    def _diag(self, task: str, level, message: str, values: dict) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=level, name=f"{NODE_NAME}: {task}", message=message,
                              hardware_id="metareason_ros")
        st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        arr.status = [st]
        self._pub_diag.publish(arr)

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
            if not self._worker.alive:
                self.get_logger().error(f"planning worker (pid {self._worker.pid}) is gone; "
                                        "starting a new one")
                self._worker.close()
                self._worker = PlanningWorker(self.robot)
            return self._worker

    def _ready_worker(self, state: _MapState) -> PlanningWorker:
        """A worker that holds ``state``'s map (rebuilt there if the worker was restarted)."""
        worker = self._worker
        if worker.alive:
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
        response.plan = self._handle(request.start, request.goal, "make_plan")
        return response

    def _on_initial_pose(self, msg: PoseWithCovarianceStamped) -> None:
        ps = PoseStamped()
        ps.header = msg.header
        ps.pose = msg.pose.pose
        self._initial_pose = ps

    def _on_goal(self, msg: PoseStamped) -> None:
        start = self._initial_pose
        if start is None:
            p = self.get_parameter_or("start", None)
            if p is not None and p.type_ != Parameter.Type.NOT_SET:
                x, y, yaw = p.value
                start = conv.pose_stamped(x, y, yaw, self.frame_id)
        if start is None:
            path = self._fail("START_INVALID", "no start for goal_pose: publish initialpose "
                              "(RViz '2D Pose Estimate') or set the start parameter",
                              "goal_pose", self._next_request())
        else:
            path = self._handle(start, msg, "goal_pose")
        self._pub_plan.publish(path)

    def _next_request(self) -> int:
        self._request_count += 1
        return self._request_count

    def _empty_path(self) -> Path:
        p = Path()
        p.header.frame_id = self.frame_id
        p.header.stamp = self.get_clock().now().to_msg()
        return p

    def _fail(self, code: str, reason: str, source: str, request_id: int,
              episode_id: int | None = None) -> Path:
        self.get_logger().warning(f"{source} request {request_id} failed: {code}: {reason}")
        values = {"code": code, "reason": reason, "request_id": request_id, "source": source}
        if episode_id is not None:
            values["episode_id"] = episode_id
        level = DiagnosticStatus.WARN if code == "BUSY" else DiagnosticStatus.ERROR
        self._diag(source, level, f"{code}: {reason}", values)
        return self._empty_path()

    def _handle(self, start_msg: PoseStamped, goal_msg: PoseStamped, source: str) -> Path:
        rid = self._next_request()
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
        with self._busy_lock:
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
                spec, cfg = self._run_config()
            except (PlanningError, ValueError) as exc:
                raise PlanFailure("INVALID_PLANNER", str(exc)) from None
            return self._episode_run(worker, state, poses[0], poses[1], spec, cfg, source, rid)
        except PlanFailure as exc:
            return self._fail(exc.code, exc.reason, source, rid)
        finally:
            with self._busy_lock:
                self._busy = False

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
                     spec: PlannerSpec, cfg: RunConfig, source: str, rid: int) -> Path:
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

        def on_sample(step, t, cost):
            ep.last_step = step
            ep.pub_times[step] = time.monotonic()
            pub_profile(profile_msg(ep.id, step, ep.steps, t, cost, first["cost"],
                                    ep.running_time))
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
            if reason in ("stopped_in_phase1", "shutdown"):
                raise PlanFailure("CANCELED", "planning was stopped before a first solution")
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
    def _on_decision(self, msg: Float64MultiArray) -> None:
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
    def on_shutdown(self) -> None:
        with self._busy_lock:
            self._shutting_down = True
        ep = self._episode
        if ep is not None:
            ep.stop.stop("shutdown")
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:  # let the stopped plan return and answer
            with self._busy_lock:
                if not self._busy:
                    break
            time.sleep(0.01)
        if self._listener is not None:
            self._listener.close()
            self._listener_node.destroy_node()
            self._listener = None
        with self._worker_lock:
            self._worker.close()
        self.get_logger().info("shutting down")


def main(args=None) -> int:
    return run(PlannerNode, args, num_threads=6, prog=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
