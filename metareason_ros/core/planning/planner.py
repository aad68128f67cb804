"""Anytime OMPL planning for an SE(2) robot on a workspace, recording the performance profile.

Phase 1 runs until the first exact solution (or the phase-1 limit); phase 2 improves it for the
running time. The profile is sampled at T + 1 evenly spaced decision steps from the first solution,
inside OMPL's termination condition: that function runs on the solving thread between planner
iterations, so samples are on time even though ``solve()`` holds the GIL. The same condition reads
a stop flag, so a stop from any thread ends ``solve()`` within about one iteration.

PRM* never reports its best cost through the bindings (its progress property stays NaN); it runs in
slices that end at each decision step, keeping its roadmap. Each slice ends with a search of the
whole roadmap (the bindings' single-threaded ``solve()`` checks for a solution whenever roadmap
growth stops), so the path it adds is the best the roadmap holds at that moment. The
ProblemDefinition cannot be asked for it: the bindings file every PRM* solution under the
planner's best cost, which stays NaN, so its solution list is in no cost order and
``getSolutionPath()`` returns an arbitrary earlier path (profiles read that way improved only when
the list's ordering happened to surface a newer one, at the same steps in every run). The
recorder therefore takes the slice's own solution and clears the list after each slice.
"""
from __future__ import annotations

import functools
import math
import sys
import threading
import time
import weakref
from dataclasses import dataclass, field

import numpy as np

from metareason_ros.core import defaults
from metareason_ros.core.world.collision import CSpaceMap, kernels
from metareason_ros.core.planning.profile import Profile
from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.core.planning.paths import densify, with_goal

ANYTIME_PLANNERS = ("RRTstar", "InformedRRTstar", "SORRTstar", "PRMstar", "LazyPRMstar",
                    "BITstar", "ABITstar", "AITstar", "EITstar")
# The RRT* family's default range: this fraction of the map's larger side, at most RANGE_CELLS
# map cells. On the paper's 500 m maps (500 cells) that is its range of 100 (a fast, poor first
# solution); on a 16 m building at 5 cm 3.2 m. On a 200 m floor the fraction alone would give
# 40 m, and OMPL's RRT* drops an extension whose motion collides (no partial extension), so in
# 8 m rooms almost every one failed; the cap (5 m there) keeps the range at the scale of the
# local free space while leaving every map of up to 500 cells a side as it was.
RANGE_FRACTION = 0.2
RANGE_CELLS = 100
_RANGED = ("RRTstar", "InformedRRTstar", "SORRTstar")
GUIDE_SHARE = 0.5  # guided sampling: this share of the samples near the relaxed route
GUIDE_AUTO_CELLS = 512 * 512  # guide "auto": on for maps of more cells (the paper's: 500 x 500)
GUIDE_MODES = ("auto", "on", "off")


def guide_for(mode: str, workspace) -> bool:
    """Whether a run on ``workspace`` samples near the relaxed route: ``on``, ``off``, or
    ``auto``: on for maps of more than GUIDE_AUTO_CELLS cells, so that the paper's maps (and
    the shipped models' profiles) plan as they were recorded, and large buildings get first
    solutions (`metareason bench routes`)."""
    if isinstance(mode, bool):  # YAML reads an unquoted on / off as a boolean
        mode = "on" if mode else "off"
    if mode not in GUIDE_MODES:
        raise PlanningError("INVALID_CONFIG", f"guide: must be one of {', '.join(GUIDE_MODES)}, "
                            f"got {mode!r}")
    if mode == "auto":
        return workspace.width * workspace.height > GUIDE_AUTO_CELLS
    return mode == "on"


def default_params(name: str, larger_side_m: float, resolution: float | None = None) -> dict:
    """The OMPL parameters ``name`` gets on a map whose larger side is ``larger_side_m`` metres
    (of cells of ``resolution`` m) unless the caller gives them."""
    if name in _RANGED:
        r = RANGE_FRACTION * float(larger_side_m)
        if resolution:
            r = min(r, RANGE_CELLS * float(resolution))
        return {"range": r}
    return {}


_SLICED = {"PRMstar"}
SLICE = 0.005  # seconds: the longest slice of a sliced planner's run (see _Run._slice_target)
# Work units charged per planner iteration (termination-condition call) on top of one per checked
# state; ``PlanResult.work`` counts these units whatever the clock.
PTC_WORK = 25
# The work clock, "v1": units / rate, rates measured by `metareason bench planner` on this
# project's 2-core machine. Kept so that datasets recorded on it resume and read the same.
WORK_RATES = {"RRTstar": 2.1e6, "InformedRRTstar": 2.1e6, "SORRTstar": 2.1e6,
              "PRMstar": 8.5e6, "LazyPRMstar": 9.0e4, "BITstar": 1.1e6, "ABITstar": 1.1e6,
              "AITstar": 1.1e6, "EITstar": 1.1e6}


@dataclass(frozen=True)
class WorkModel:
    """Simulated seconds of planner work: ``per_state`` x checked states + ``per_iteration`` x
    iterations + ``per_growth`` x the sum over iterations k of k ** ``exponent`` +
    ``per_search`` x the roadmap-search sum (Lazy PRM*: iterations x the share of the map in
    the ellipse of paths shorter than the best cost, summed over iterations) + ``per_live_search``
    x the live-roadmap search sum + ``per_removal`` x the vertex-removal sum (both Lazy PRM*, v3)
    + ``per_slice_search`` x the slice-search sum (PRM*, v3: each slice's milestones).

    The growth and search terms make the clock proportional to CPU time as the budget grows:
    an iteration costs more as the tree or roadmap grows (nearest-neighbour queries, rewiring,
    Lazy PRM*'s A* over the roadmap), which a count of checked states does not see. v3 charges
    Lazy PRM* for what its code does: every search renumbers and initialises the whole live
    roadmap (n vertices: sampled minus removed) and expands the part of it inside the ellipse of
    shorter paths (a share that saturates, since A* with a straight-line heuristic expands far
    fewer vertices than the ellipse holds on cluttered maps), so each iteration after the first
    solution adds n x min(1, share / ``SEARCH_SATURATION``); every vertex that fails its check is
    removed and each of its ~ln n neighbours relabels its component by a breadth-first pass over
    the roadmap's ~n ln n edges, so each removal adds n ln(n)^2. Coefficients are CPU seconds
    fitted (non-negative least squares, `scripts/fit_work_model.py`) to long runs on eight
    workspaces of the five study distributions on this project's 2-core machine;
    `metareason bench clock` measures the result on other problems.
    """

    per_state: float
    per_iteration: float
    per_growth: float = 0.0
    exponent: float = 0.0
    per_search: float = 0.0
    per_live_search: float = 0.0
    per_removal: float = 0.0
    per_slice_search: float = 0.0

    def seconds(self, states: float, iterations: float, growth: float, search: float = 0.0,
                live_search: float = 0.0, removals: float = 0.0,
                slice_search: float = 0.0) -> float:
        return self.per_state * states + self.per_iteration * iterations + \
            self.per_growth * growth + self.per_search * search + \
            self.per_live_search * live_search + self.per_removal * removals + \
            self.per_slice_search * slice_search


SEARCH_SATURATION = 0.1  # the ellipse share above which Lazy PRM*'s A* costs no more (v3)
WORK_MODEL = "v3"  # the work clock of new runs (RunConfig.work_model)
_V2 = {"RRTstar": WorkModel(2.01e-07, 0.0, 2.77e-05, 0.25),
       "PRMstar": WorkModel(5.06e-08, 5.06e-05, 1.89e-05, 0.25),
       "LazyPRMstar": WorkModel(0.0, 8.15e-06, 3.54e-08, 1.0, 1.83e-07)}
_V2["InformedRRTstar"] = _V2["SORRTstar"] = _V2["RRTstar"]
for _name in ("BITstar", "ABITstar", "AITstar", "EITstar"):  # not fitted: v1's rate, no growth
    _V2[_name] = WorkModel(1.0 / WORK_RATES[_name], PTC_WORK / WORK_RATES[_name])
# v3 (2026-12-21): Lazy PRM* charged per live-roadmap search and vertex removal
# (`scripts/fit_work_model.py --planner LazyPRMstar --time 4 --terms live_search removals`), PRM*
# per slice search too, in two rounds since its slices end on its own clock (`--planner PRMstar
# --model v2 --time 4 --terms states iterations growth slice_search`, then the same with
# `--time 5 --trace-on` that fit: reports/work_model_fit_PRMstar*.json); RRT* v2's shape (a refit
# that day was no better: reports/work_model_fit_RRTstar.json) at that day's level: v2's RRT*
# read 2.86 CPU seconds per clock second in that morning's `metareason bench clock --problems 4
# --repeats 3` (median over 1, 2 and 5 s), so its coefficients are 2.86 times v2's (the host
# drifts: `--models v2 --planners RRTstar` 40 minutes later read 2.30,
# reports/bench_clock_rrt_v2.json)
_RRT_V3 = WorkModel(5.75e-07, 0.0, 7.92e-05, 0.25)
_V3 = dict(_V2, LazyPRMstar=WorkModel(0.0, 0.0, per_live_search=3.01e-07, per_removal=6.58e-08),
           PRMstar=WorkModel(4.31e-08, 7.08e-05, 4.77e-05, 0.25, per_slice_search=6.47e-07),
           RRTstar=_RRT_V3, InformedRRTstar=_RRT_V3, SORRTstar=_RRT_V3)
WORK_MODELS = {"v1": {n: WorkModel(1.0 / r, PTC_WORK / r) for n, r in WORK_RATES.items()},
               "v2": _V2, "v3": _V3}


def work_model(planner: str, version: str = WORK_MODEL, rate: float | None = None) -> WorkModel:
    """The work clock of ``planner``; ``rate`` (units/s) overrides it with a v1-style clock."""
    if rate:
        return WorkModel(1.0 / rate, PTC_WORK / rate)
    if version not in WORK_MODELS:
        raise PlanningError("INVALID_CONFIG", f"work_model must be one of "
                            f"{', '.join(sorted(WORK_MODELS))}, got {version!r}")
    return WORK_MODELS[version][planner]


_SEARCH_EACH_ITERATION = {"LazyPRMstar"}
_PROPERTY_COST = {"LazyPRMstar": "best cost REAL"}


class PlanningError(ValueError):
    """A request that cannot be planned; ``code`` is a Nav2-style reason."""

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


@dataclass
class PlannerSpec:
    """Which OMPL planner, with which of its parameters (OMPL's own names, e.g. ``range``)."""

    name: str = "RRTstar"
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.name not in ANYTIME_PLANNERS:
            raise PlanningError("UNKNOWN_PLANNER", f"planner {self.name!r} is not one of "
                                f"{', '.join(ANYTIME_PLANNERS)}")
        self.params = dict(self.params or {})  # defaults per map: default_params


@dataclass
class RunConfig:
    """How long and how finely to run: running time (s) of phase 2, decision steps T, ..."""

    running_time: float = defaults.RUNNING_TIME
    steps: int = defaults.STEPS
    phase1_time: float = defaults.PHASE1_TIME
    goal_tolerance: float = 1.0  # OMPL's SE(2) distance: metres + 0.5 x |yaw difference|
    seed: int | None = None
    # "wall": steady clock; "work": collision-checking work (reproducible); "cpu": this
    # process's CPU time (long reference runs that other load must not shorten)
    clock: str = defaults.CLOCK
    work_rate: float | None = None  # units per simulated second (a v1 clock); None: work_model
    work_model: str = WORK_MODEL  # "v3" (CPU-proportional at every budget); "v2", "v1": old data
    record_profile: bool = True  # False only to measure what recording costs
    # Also keep every improvement (PlanResult.events): the profile of any shorter budget and
    # any T is then derived from this one run (profile.profile_from_events).
    record_events: bool = False
    # A path for a controller (paths.py): poses at most this many metres apart (0: OMPL's
    # waypoints), and with exact_goal the goal pose itself as the last one, both re-verified.
    path_resolution: float = 0.0
    exact_goal: bool = False
    # Guided sampling (GUIDE_SHARE of the samples near the relaxed 2D route from start to goal):
    # first solutions on long routes through doors. Off by default, so that datasets and the
    # shipped models' profiles (the paper's maps) are unchanged; the node's ``guide: auto``
    # turns it on beyond the paper's map size.
    guide: bool = False

    def __post_init__(self):
        for name in ("running_time", "phase1_time", "goal_tolerance", "work_rate"):
            v = getattr(self, name)
            if v is None and name == "work_rate":
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise PlanningError("INVALID_CONFIG", f"{name} must be a finite number > 0, "
                                    f"got {v!r}")
        if not (isinstance(self.steps, int) and self.steps >= 1):
            raise PlanningError("INVALID_CONFIG", f"steps must be an integer >= 1, got "
                                f"{self.steps!r}")
        if self.work_model not in WORK_MODELS:
            raise PlanningError("INVALID_CONFIG", f"work_model must be one of "
                                f"{', '.join(sorted(WORK_MODELS))}, got {self.work_model!r}")
        if self.clock not in ("wall", "work", "cpu"):
            raise PlanningError("INVALID_CONFIG", f"clock must be 'wall', 'work' or 'cpu', "
                                f"got {self.clock!r}")
        if not (math.isfinite(self.path_resolution) and self.path_resolution >= 0):
            raise PlanningError("INVALID_CONFIG", f"path_resolution must be a finite number "
                                f">= 0, got {self.path_resolution!r}")


@dataclass
class PlanResult:
    """What a planning request produced. ``path`` is (N, 3) poses; empty when status != solved."""

    status: str  # "solved" | "no_solution"
    # "running_time" | "phase1_timeout" | "stopped_in_phase1" | the StopHandle's reason: "stopped",
    # "policy" (an in-process policy), "metareasoner", "shutdown" (the node), "first" (bench);
    # "verification_failed" when the returned path fails the independent collision check;
    # "no_route" (phase 1 ended and no path can exist), "goal_unreachable" (exact_goal: the
    # last stretch to the goal pose collides)
    stop_reason: str
    path: np.ndarray
    cost: float  # OMPL's SE(2) path length: metres + 0.5 x radians turned (the profile's unit)
    profile: Profile | None
    work: int  # work units, all phases: checked states + PTC_WORK per iteration
    verified: bool
    seconds: float  # wall-clock seconds of the whole request
    solve_returned_at: float = math.nan  # steady clock when the last solve() returned
    solve_seconds: float = math.nan  # wall-clock seconds spent inside solve()
    iterations: int | None = None  # the planner's own iteration count, where it reports one
    clock_seconds: float = math.nan  # the run's clock (work or steady) when it returned
    # (n, 2): (time, cost) of the first solution (time 0) and of every new best cost, time on
    # the profile's clock since the first solution (see profile.profile_from_events for which
    # time is stored); None unless RunConfig.record_events
    events: np.ndarray | None = None
    # what the caller should know beyond the status: e.g. k instances, one of which died
    notes: tuple = ()


class StopHandle:
    """Thread-safe stop request for one planning run; ``stop()`` may be called from any thread."""

    def __init__(self):
        self._event = threading.Event()
        self._callbacks = []
        self.requested_at: float | None = None
        self.reason = ""

    def stop(self, reason: str = "stopped") -> None:
        if not self._event.is_set():
            self.requested_at = time.monotonic()
            self.reason = reason
            self._event.set()
            for fn in list(self._callbacks):
                fn()

    def add_callback(self, fn) -> None:
        """Call ``fn()`` when the stop is requested (at once if it already was); e.g. to
        forward it to a planning worker process."""
        self._callbacks.append(fn)
        if self._event.is_set():
            fn()

    def is_set(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until a stop is requested or ``timeout`` seconds pass; True if requested."""
        return self._event.wait(timeout)


class _WorkCounter:
    """The work units of the run in progress. The checkers OMPL holds count here rather than on
    the PlanningContext: a closure over the context, held by its SpaceInformation (C++), is a
    reference cycle Python's collector cannot see, and every context (its C-space map, ~30 MB)
    would stay in memory for the life of the process."""

    __slots__ = ("n", "state_checks", "state_fails")

    def __init__(self):
        self.n = 0
        self.state_checks = 0  # calls of the validity checker (PRM*'s passing ones: milestones)
        self.state_fails = 0  # failed state checks (each removes a Lazy PRM* vertex)


class PlanningContext:
    """Everything built once per (workspace, robot): the C-space map and OMPL's space set-up."""

    @property
    def work(self) -> int:
        return self._counter.n

    @work.setter
    def work(self, value: int) -> None:
        self._counter.n = value

    def __init__(self, workspace: Workspace, robot: Robot | None = None, *, n_yaw: int = 64,
                 margin: float = 0.25, cspace: CSpaceMap | None = None):
        """``cspace``: the workspace's C-space map when the caller has it already (an
        incremental ``CSpaceMap.update``); else it is built here."""
        from metareason_ros.core.planning._ompl import ob  # lazy: pulls ompl

        self._counter = _WorkCounter()
        self.run_in_progress: _Run | None = None
        self.workspace = workspace
        self.robot = robot or Robot.l_shape()
        self.cspace = cspace if cspace is not None else \
            CSpaceMap.build(workspace, self.robot, n_yaw=n_yaw, margin=margin)
        k = kernels()
        self._state_free = k["state_free"]
        self._motion_free = k["motion_free"]
        self._exact_free = k["exact_free"]
        self.work = 0
        self.space = ob.SE2StateSpace()
        bounds = ob.RealVectorBounds(2)
        xmin, ymin, xmax, ymax = workspace.bounds
        bounds.setLow(0, xmin)
        bounds.setLow(1, ymin)
        bounds.setHigh(0, xmax)
        bounds.setHigh(1, ymax)
        self.space.setBounds(bounds)
        self.si = ob.SpaceInformation(self.space)
        self.si.setStateValidityChecker(ob.StateValidityCheckerFn(self._make_validity_fn()))
        self._mv = _make_motion_validator(self)
        self.si.setMotionValidator(self._mv)
        self.si.setup()
        # Compile (or load from numba's cache) before the first request needs it.
        self.cspace.free_states(np.zeros(1), np.zeros(1), np.zeros(1))
        self.cspace.motion_free((xmin, ymin, 0.0), (xmin, ymin, 0.1))

    # ------------------------------------------------------------ checkers for OMPL
    def _make_validity_fn(self):
        cs = self.cspace
        n, h, w = cs.shape
        ox, oy, inv = cs.origin_x, cs.origin_y, 1.0 / cs.resolution
        per_rad = n / (2 * math.pi)
        pi = math.pi
        occ, fp, margin = cs.occupied, cs.footprint, cs.margin
        counter = self._counter  # not ctx itself: see _WorkCounter
        if cs.mode == "band":
            # One byte a cell decides most states; a band cell's class is the compiled check's.
            table, hw = memoryview(cs.cmap[1]).cast("B"), 0  # no copy: may be shared memory
            check = functools.partial(self._state_free, cs.cmap)
        else:
            table, hw = memoryview(cs.cube).cast("B"), h * w
            check = self._exact_free

        def is_valid(s):
            counter.n += 1
            counter.state_checks += 1
            x = s.getX()
            y = s.getY()
            u = (x - ox) * inv
            v = (y - oy) * inv
            if u < 0.0 or v < 0.0 or u >= w or v >= h:
                counter.state_fails += 1
                return False
            yaw = s.getYaw()
            c = table[(int((yaw + pi) * per_rad) % n) * hw + int(v) * w + int(u)]
            if c == 0:
                return True
            if c == 2 or not check(occ, fp, ox, oy, inv, margin, x, y, yaw):
                counter.state_fails += 1
                return False
            return True

        return is_valid

    # ------------------------------------------------------------ requests
    def check_pose(self, pose, which: str) -> None:
        """Raise PlanningError(<WHICH>_OUTSIDE_MAP / _OCCUPIED / _INVALID) for a bad pose."""
        tag = which.upper()
        try:
            x, y, yaw = (float(v) for v in pose)
        except (TypeError, ValueError) as exc:
            raise PlanningError(f"{tag}_INVALID", f"{which} must be (x, y, yaw)") from exc
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            raise PlanningError(f"{tag}_INVALID", f"{which} pose contains NaN or infinity: "
                                f"({x}, {y}, {yaw})")
        if not bool(self.workspace.in_bounds(x, y)):
            xmin, ymin, xmax, ymax = self.workspace.bounds
            raise PlanningError(f"{tag}_OUTSIDE_MAP", f"{which} ({x:.2f}, {y:.2f}) is outside "
                                f"the map [{xmin:.1f}, {xmax:.1f}] x [{ymin:.1f}, {ymax:.1f}]")
        cs = self.cspace
        if not self._state_free(cs.cmap, cs.occupied, cs.footprint, cs.origin_x, cs.origin_y,
                                1.0 / cs.resolution, cs.margin, x, y, _wrap(yaw)):
            raise PlanningError(f"{tag}_OCCUPIED", f"the robot at {which} ({x:.2f}, {y:.2f}, "
                                f"yaw {yaw:.2f}) overlaps an obstacle or the map's edge")

    def plan(self, start, goal, planner: PlannerSpec | None = None,
             config: RunConfig | None = None, stop: StopHandle | None = None,
             on_sample=None, on_first_solution=None) -> PlanResult:
        """Plan from start to goal (x, y, yaw); see the module docstring for the two phases.

        ``on_first_solution(cost)`` and ``on_sample(step, time_s, cost)`` run on the solving
        thread (keep them short); ``on_sample`` returning True stops the run at that step.
        """
        from metareason_ros.core.planning._ompl import ob, og, ou  # lazy: pulls ompl

        planner = planner or PlannerSpec()
        config = config or RunConfig()
        self.check_pose(start, "start")
        self.check_pose(goal, "goal")
        t_request = time.monotonic()
        if config.seed is not None:
            # OMPL logs that re-seeding "will not lead to deterministic sampling"; with 1.7.0
            # it does (a seeded run repeats exactly under the work clock, see the tests).
            ou.setLogLevel(ou.LOG_NONE)
            ou.RNG.setSeed(int(config.seed) & 0x7FFFFFFF or 1)
            ou.setLogLevel(ou.LOG_WARN)
        pdef = ob.ProblemDefinition(self.si)
        pdef.setStartAndGoalStates(self._state(start), self._state(goal), config.goal_tolerance)
        pl = getattr(og, planner.name)(self.si)
        params = pl.params()
        for key, value in {**default_params(planner.name, max(self.workspace.size_m),
                                            self.workspace.resolution),
                           **planner.params}.items():
            if not params.hasParam(key):
                raise PlanningError("INVALID_PLANNER_PARAM", f"{planner.name} has no parameter "
                                    f"{key!r}; it has {sorted(params.getParams().keys())}")
            if not params.setParam(key, str(value)):
                raise PlanningError("INVALID_PLANNER_PARAM", f"{planner.name}: value {value!r} "
                                    f"rejected for {key!r}")
        t_guide = time.monotonic()
        guide = self.route(start, goal, config.goal_tolerance) if config.guide else None
        if config.guide and guide is None:  # the relaxed search proves no path exists
            return PlanResult("no_solution", "no_route", np.zeros((0, 3)), math.inf, None, 0,
                              False, time.monotonic() - t_request)
        self._use_sampler(guide)
        pl.setProblemDefinition(pdef)
        pl.setup()
        self.work = 0
        run = _Run(self, pl, pdef, planner.name, config, stop or StopHandle(), on_sample,
                   on_first_solution, math.hypot(goal[0] - start[0], goal[1] - start[1]))
        run.goal = tuple(float(v) for v in goal)
        run.guide = guide
        if config.guide and config.clock == "wall":
            run.t0 = t_guide  # the route search is part of phase 1's budget
        # solve() holds the GIL; a short switch interval lets other threads (a stop request,
        # a ROS executor) in between the termination condition's calls within ~1 ms.
        old_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(old_interval, 0.001))
        self.run_in_progress = run  # for callbacks that read its work counters
        try:
            run.execute()
        finally:
            sys.setswitchinterval(old_interval)
            self.run_in_progress = None
        res = run.result(time.monotonic() - t_request)
        if res.stop_reason == "phase1_timeout" and guide is None and \
                not self.reachable(start, goal, config.goal_tolerance):
            res.stop_reason = "no_route"  # (a guided run had its route: a path may exist)
        return res

    def reachable(self, start, goal, tolerance: float) -> bool:
        """False only when no path can exist: the goal region is not connected to the start
        through cells that the robot fits at some yaw (a relaxation of the C-space, so True
        does not promise a path). Tells "no path" (NO_VALID_PATH) from "none found in time"."""
        return self.route(start, goal, tolerance) is not None

    def route(self, start, goal, tolerance: float):
        """The relaxed 2D route from start to goal (world/relaxed.py: A* over the cells the
        robot fits at some yaw, coarsened to about 1 M cells), (n, 2) points, or None when no
        path can exist. About 0.1-0.3 s on a 16 M-cell map once its passable cells are known
        (computed once per map)."""
        from metareason_ros.core.world.relaxed import relaxed_route  # lazy: pulls numba (~0.25 s)

        cs = self.cspace
        return relaxed_route(cs.passable(), cs.resolution, np.asarray(start, float),
                             np.asarray(goal, float), float(tolerance), cs.origin_x,
                             cs.origin_y)

    def _use_sampler(self, route) -> None:
        """The space's state sampler for the next run: near ``route`` (GUIDE_SHARE of the
        samples, the rest uniform), or OMPL's own when ``route`` is None."""
        from metareason_ros.core.planning._ompl import ob  # lazy: pulls ompl

        if route is None:
            self.space.clearStateSamplerAllocator()
            self._guided = []
            return
        sigma = max(2.0 * self.robot.circumscribed_radius,
                    4.0 * self.cspace.resolution * _route_coarsening(self.cspace))
        keep = self._guided = []  # the bindings hold no reference to a Python sampler

        def allocate(space):
            sampler = _guided_sampler_class()(space, route, sigma, self.workspace.bounds)
            keep.append(sampler)
            return sampler

        self.space.setStateSamplerAllocator(ob.StateSamplerAllocator(allocate))

    def _state(self, pose):
        from metareason_ros.core.planning._ompl import ob  # lazy: pulls ompl

        s = ob.State(self.space)
        s().setX(float(pose[0]))
        s().setY(float(pose[1]))
        s().setYaw(float(_wrap(pose[2])))
        return s


def _route_coarsening(cs) -> int:
    from metareason_ros.core.world.relaxed import coarsening  # lazy: pulls numba (~0.25 s)

    return coarsening(cs.occupied.shape)


_SAMPLER_CLASS = []


def _guided_sampler_class():
    """An OMPL StateSampler that draws GUIDE_SHARE of its uniform samples near a 2D route (a
    point uniform along the route by length, Gaussian noise of ``sigma`` m, any yaw) and the
    rest, and every near / Gaussian sample, from OMPL's default sampler. Made once, as the
    motion validator class."""
    if not _SAMPLER_CLASS:
        import random  # with the OMPL sampler class, made once

        from metareason_ros.core.planning._ompl import ob  # lazy: pulls ompl

        class GuidedSampler(ob.StateSampler):
            def __init__(self, space, route, sigma, bounds):
                super().__init__(space)
                self.base = space.allocDefaultStateSampler()
                seg = np.hypot(*np.diff(route, axis=0).T)
                self.route, self.cum = route, np.concatenate(([0.0], np.cumsum(seg)))
                self.total = float(self.cum[-1])
                self.sigma, self.bounds = float(sigma), bounds
                self.rng = random.Random(int(ou_seed()))

            def sampleUniform(self, state):
                rng = self.rng
                if self.total <= 0.0 or rng.random() >= GUIDE_SHARE:
                    self.base.sampleUniform(state)
                    return
                s = rng.random() * self.total
                i = min(int(np.searchsorted(self.cum, s, side="right")) - 1, len(self.route) - 2)
                t = (s - self.cum[i]) / max(self.cum[i + 1] - self.cum[i], 1e-12)
                p = self.route[i] + t * (self.route[i + 1] - self.route[i])
                xmin, ymin, xmax, ymax = self.bounds
                state.setX(min(max(p[0] + rng.gauss(0.0, self.sigma), xmin), xmax))
                state.setY(min(max(p[1] + rng.gauss(0.0, self.sigma), ymin), ymax))
                state.setYaw(rng.uniform(-math.pi, math.pi))

            def sampleUniformNear(self, state, near, distance):
                self.base.sampleUniformNear(state, near, distance)

            def sampleGaussian(self, state, mean, stddev):
                self.base.sampleGaussian(state, mean, stddev)

        _SAMPLER_CLASS.append(GuidedSampler)
    return _SAMPLER_CLASS[0]


def ou_seed() -> int:
    """A seed for the guided sampler's own draws from OMPL's generator (so a seeded run
    repeats)."""
    from metareason_ros.core.planning._ompl import ou  # lazy: pulls ompl

    return ou.RNG().uniformInt(0, 2**31 - 2)


_VALIDATOR_CLASS = []


def _validator_class():
    """One MotionValidator subclass for every context, made once: a class made per context
    sits in a reference cycle (class <-> its methods) that only the cyclic collector frees, and
    its closure would keep that context's C-space arrays (a map's worth of memory) until then."""
    if not _VALIDATOR_CLASS:
        from metareason_ros.core.planning._ompl import ob  # lazy: pulls ompl

        class CompiledMotionValidator(ob.MotionValidator):
            def checkMotion(self, s1, s2, *last_valid):
                r = self.motion(*self.args, s1.getX(), s1.getY(), s1.getYaw(), s2.getX(),
                                s2.getY(), s2.getYaw())
                self.counter.n += r if r > 0 else -r
                if r > 0:
                    return True
                if last_valid:  # the (State*, double) overload: report the start as last valid
                    lv = last_valid[0]
                    lv.second = 0.0
                    if lv.first is not None:
                        self.si().copyState(lv.first, s1)
                return False

        _VALIDATOR_CLASS.append(CompiledMotionValidator)
    return _VALIDATOR_CLASS[0]


def _make_motion_validator(ctx: PlanningContext):
    """A MotionValidator whose whole motion check is one compiled call."""
    mv = _validator_class()(ctx.si)
    mv.args = ctx.cspace.kernel_args()
    mv.motion = ctx._motion_free
    mv.counter = ctx._counter
    mv.si = weakref.ref(ctx.si)  # the validator is owned by si: a strong reference is a cycle
    return mv


class _Run:
    """One planning run: the termination condition, profile sampling and stopping."""

    def __init__(self, ctx, pl, pdef, name, config, stop, on_sample, on_first, distance):
        self.ctx, self.pl, self.pdef, self.name = ctx, pl, pdef, name
        self.cfg, self.stop, self.on_sample, self.on_first = config, stop, on_sample, on_first
        T = config.steps
        self.costs = np.full(T + 1, np.nan)
        self.times = np.full(T + 1, np.nan)
        self.next_step = 0
        self.t0 = time.monotonic()
        self._cpu0 = time.process_time() if config.clock == "cpu" else 0.0
        self.t_first: float | None = None  # clock value at the first solution
        self.phase1_s = math.nan
        self.stop_reason = ""
        self.solve_returned_at = math.nan  # steady clock, for stop-latency measurements
        self.solve_seconds = 0.0
        self.stop_seen_at = math.nan  # steady clock when the termination condition saw the stop
        # Work-clock counters (see WorkModel): iterations (termination-condition calls), the
        # checked states of this run, and the growth sum of k ** exponent.
        self.iterations = 0
        self.growth = 0.0
        self.model = work_model(name, config.work_model, config.work_rate) \
            if config.clock == "work" else None
        self._exponent = self.model.exponent if self.model else 0.0
        # Lazy PRM* searches its roadmap every iteration once start and goal connect: A* expands
        # the vertices inside the ellipse of paths shorter than the best cost, so each search
        # is charged iterations x that ellipse's share of the map.
        self.search = 0.0
        # v3 (see WorkModel): the live roadmap (sampled minus removed vertices) searched each
        # iteration after the first solution, and the relabelling each removed vertex costs.
        self.live_search = 0.0
        self.removals = 0.0
        self._removed0 = self._removed_seen = ctx._counter.state_fails
        # PRM* (v3): each slice's solve() ends with a search of the roadmap, so every slice is
        # charged its milestones (passing state checks so far).
        self.slice_search = 0.0
        self._valid0 = ctx._counter.state_checks - ctx._counter.state_fails
        self._distance = float(distance)
        xmin, ymin, xmax, ymax = ctx.workspace.bounds
        self._area = max((xmax - xmin) * (ymax - ymin), 1e-9)
        self._search_every_iteration = name in _SEARCH_EACH_ITERATION
        self.best_sliced = math.inf
        self.best_sliced_path = np.zeros((0, 3))
        self.events = [] if config.record_events else None
        self._event_cost = math.inf
        self._prev_rel = 0.0
        self.dt = config.running_time / T
        if name in _SLICED:
            self.read_cost = self._cost_from_solution
        elif name in _PROPERTY_COST:
            prop = pl.getPlannerProgressProperties()[_PROPERTY_COST[name]]
            self.read_cost = lambda: float(prop())
        else:
            best = pl.bestCost
            self.read_cost = lambda: best().value()

    # -- clocks
    def now(self) -> float:
        if self.model is not None:
            k = self.iterations
            return self.model.seconds(self.ctx.work - PTC_WORK * k, k, self.growth,
                                      self.search, self.live_search, self.removals,
                                      self.slice_search)
        if self.cfg.clock == "cpu":
            return time.process_time() - self._cpu0
        return time.monotonic() - self.t0

    def _cost_from_solution(self) -> float:
        # The list holds at most the last slice's solution (cleared below), which is the best
        # path of the roadmap when that slice ended; the least of them is kept all the same.
        if self.pdef.hasExactSolution():
            path = self.pdef.getSolutionPath()
            cost = path.length()
            if cost < self.best_sliced:
                self.best_sliced = cost
                self.best_sliced_path = _poses(path)
        if self.pdef.getSolutionCount():
            self.pdef.clearSolutionPaths()
        return self.best_sliced

    # -- the termination condition: called between planner iterations on the solving thread
    def _count(self) -> None:
        k = self.iterations = self.iterations + 1
        if self._exponent:
            self.growth += k ** self._exponent
        if self._search_every_iteration and self.model:
            removed = self.ctx._counter.state_fails
            n = max(k - (removed - self._removed0), 2)
            if self.t_first is not None:
                share = self._ellipse_share(self.read_cost())
                self.search += k * share
                self.live_search += n * min(1.0, share / SEARCH_SATURATION)
            if removed != self._removed_seen:
                log_n = math.log(n)
                self.removals += (removed - self._removed_seen) * n * log_n * log_n
                self._removed_seen = removed
        self.ctx.work += PTC_WORK

    def counters(self) -> dict:
        """The work clock's inputs so far (what ``WorkModel.seconds`` is given): what
        `scripts/fit_work_model.py` fits CPU time to."""
        k = self.iterations
        return {"states": self.ctx.work - PTC_WORK * k, "iterations": k,
                "growth": self.growth, "search": self.search,
                "live_search": self.live_search, "removals": self.removals,
                "slice_search": self.slice_search}

    def _ellipse_share(self, cost: float) -> float:
        """Share of the map inside the ellipse of paths no longer than ``cost`` (foci start
        and goal), capped at 1."""
        if not math.isfinite(cost):
            return 1.0
        d = self._distance
        area = 0.25 * math.pi * cost * math.sqrt(max(cost * cost - d * d, 0.0))
        return min(1.0, area / self._area)

    def _ptc(self) -> bool:
        self._count()
        if self.stop.is_set():
            if self.stop_seen_at != self.stop_seen_at:  # NaN: first sight
                self.stop_seen_at = time.monotonic()
            return True
        now = self.now()
        if self.t_first is None:
            if now > self.cfg.phase1_time:
                return True
            cost = self.read_cost()
            if math.isfinite(cost):
                self._first(now, cost)
            return False
        rel = now - self.t_first
        if self.events is not None:
            self._event(rel, self.read_cost())
        if not self.cfg.record_profile:
            return rel >= self.cfg.running_time
        if rel < self.next_step * self.dt:
            return False
        return self._sample(rel)

    def _event(self, rel: float, cost: float) -> None:
        """A new best cost seen at clock ``rel`` is stored with the previous observation's
        time: it came after that one, so a profile sampled at any time t > that has it."""
        if cost < self._event_cost:
            self.events.append((self._prev_rel, cost))
            self._event_cost = cost
        self._prev_rel = rel

    def _first(self, now: float, cost: float) -> None:
        self.t_first = now
        self.phase1_s = now
        if self.events is not None:
            self._event(0.0, cost)
        if self.on_first is not None:
            self.on_first(cost)
        if self.cfg.record_profile:
            self._sample(0.0, cost)

    def _sample(self, rel: float, cost: float | None = None) -> bool:
        """Record every decision step whose time has come; True when the run must end."""
        if cost is None:
            cost = self.read_cost()
        T = self.cfg.steps
        while self.next_step <= T and rel >= self.next_step * self.dt:
            i = self.next_step
            self.costs[i] = cost
            self.times[i] = rel
            self.next_step += 1
            if self.on_sample is not None and self.on_sample(i, rel, cost):
                self.stop.stop("policy")
            if self.stop.is_set():
                return True
        return self.next_step > T

    # -- driving solve()
    def execute(self) -> None:
        from metareason_ros.core.planning._ompl import ob  # lazy: pulls ompl

        ptc = ob.PlannerTerminationCondition(ob.PlannerTerminationConditionFn(self._ptc))
        if self.name not in _SLICED:
            self._solve(ptc)
            if self.t_first is None and not self.stop.is_set():
                # The planner returned on its own (some do once they are sure); take its answer.
                cost = self.read_cost()
                if math.isfinite(cost):
                    self._first(self.now(), cost)
            self._finish_after_return()
            return
        # PRM*: slices that end at the next decision step (or sooner on a stop).
        while True:
            target = self._slice_target()
            slice_ptc = ob.PlannerTerminationCondition(ob.PlannerTerminationConditionFn(
                lambda: self._slice_done(target)))
            self._solve(slice_ptc)
            if self.model is not None:
                c = self.ctx._counter
                self.slice_search += max(c.state_checks - c.state_fails - self._valid0, 1)
            if self.stop.is_set():
                break
            now = self.now()
            if self.t_first is None:
                cost = self.read_cost()
                if math.isfinite(cost):
                    self._first(now, cost)
                elif now > self.cfg.phase1_time:
                    break
                continue
            if not self.cfg.record_profile:
                if now - self.t_first >= self.cfg.running_time:
                    break
                continue
            if self.events is not None:
                self._event(now - self.t_first, self.read_cost())
            if self._sample(now - self.t_first):
                break
        self._finish_after_return()

    def _solve(self, ptc) -> None:
        t = time.monotonic()
        self.pl.solve(ptc)
        self.solve_returned_at = time.monotonic()
        self.solve_seconds += self.solve_returned_at - t

    def _slice_done(self, target: float) -> bool:
        self._count()
        return self.stop.is_set() or self.now() >= target

    def _slice_target(self) -> float:
        """Where the next slice ends: the next decision step, and at least every SLICE seconds
        on a grid from the first solution, so that the slices (and so the run) are the same
        for every budget whose step is a multiple of SLICE (events then derive any of them)."""
        if self.t_first is None:
            return self.now() + min(SLICE, self.dt)
        if not self.cfg.record_profile:
            return self.t_first + self.cfg.running_time
        step = self.t_first + self.next_step * self.dt
        rel = self.now() - self.t_first
        grid = self.t_first + (math.floor(rel / SLICE + 1e-9) + 1) * SLICE
        return step if step <= grid + 1e-12 else grid

    def _finish_after_return(self) -> None:
        if self.t_first is None:
            self.stop_reason = "stopped_in_phase1" if self.stop.is_set() else "phase1_timeout"
        elif self.stop.is_set():
            self.stop_reason = self.stop.reason or "stopped"
        else:
            self.stop_reason = "running_time"
            if self.cfg.record_profile and self.next_step <= self.cfg.steps:
                # solve() returned early (e.g. an exact optimum): the rest of the profile holds.
                rel = self.now() - self.t_first
                cost = self.read_cost()
                while self.next_step <= self.cfg.steps:
                    self.costs[self.next_step] = cost
                    self.times[self.next_step] = max(rel, self.next_step * self.dt)
                    self.next_step += 1

    def _iterations(self) -> int | None:
        props = self.pl.getPlannerProgressProperties()
        if "iterations INTEGER" in props.keys():
            return int(props["iterations INTEGER"]())
        return None

    def result(self, seconds: float) -> PlanResult:
        extra = dict(solve_returned_at=self.solve_returned_at, solve_seconds=self.solve_seconds,
                     iterations=self._iterations(), clock_seconds=self.now(),
                     events=None if self.events is None else
                     np.array(self.events, dtype=float).reshape(-1, 2))
        empty = np.zeros((0, 3))
        if self.t_first is None:
            return PlanResult("no_solution", self.stop_reason, empty, math.inf, None,
                              self.ctx.work, False, seconds, **extra)
        path, cost = self._path()
        profile = None
        if self.cfg.record_profile:
            last = max(0, self.next_step - 1)
            profile = Profile(self.costs, self.times, self.cfg.running_time, self.phase1_s,
                              last, self.name)
        verified = len(path) > 0 and self.ctx.cspace.path_free(path)
        if not verified:
            return PlanResult("no_solution", "verification_failed", empty, math.inf, profile,
                              self.ctx.work, False, seconds, **extra)
        if self.cfg.exact_goal or self.cfg.path_resolution > 0:
            path = self._controller_path(path)
            if path is None:
                return PlanResult("no_solution", "goal_unreachable", empty, math.inf, profile,
                                  self.ctx.work, False, seconds, **extra)
        return PlanResult("solved", self.stop_reason, path, cost, profile, self.ctx.work,
                          True, seconds, **extra)

    def _controller_path(self, path):
        """The verified path made dense and ending exactly at the goal (RunConfig); None when
        the added last stretch to the goal collides. That stretch is checked as the planner's
        own motions are (``CSpaceMap.stretch_free``)."""
        if self.cfg.exact_goal:
            path = with_goal(path, self.goal)
            if len(path) >= 2 and not self.ctx.cspace.stretch_free(path[-2], path[-1]):
                return None
        if self.cfg.path_resolution > 0:
            path = densify(path, self.cfg.path_resolution)
        return path

    def _path(self):
        """The best solution as (N, 3) poses and its cost (OMPL's SE(2) length)."""
        if self.name in _SLICED:
            self._cost_from_solution()  # the last slice's solution, if it left one
            if not math.isfinite(self.best_sliced):
                return np.zeros((0, 3)), math.inf
            return self.best_sliced_path, float(self.best_sliced)
        if not self.pdef.hasExactSolution():
            return np.zeros((0, 3)), math.inf
        p = self.pdef.getSolutionPath()
        return _poses(p), float(p.length())


def _poses(path) -> np.ndarray:
    states = [path.getState(i) for i in range(path.getStateCount())]
    return np.array([(s.getX(), s.getY(), s.getYaw()) for s in states], dtype=float)


def _wrap(a: float) -> float:
    return (float(a) + math.pi) % (2 * math.pi) - math.pi
