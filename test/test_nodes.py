"""End to end over DDS: planner_node and metareasoner_node as real processes, a monitor node in
this process. Localhost discovery; every stack of nodes has a ROS domain id of its own.

Each test sets up the node state it needs, in any order:
- ``stack``: a planner and a meta-reasoner shared by the tests that leave them as they found
  them (the fixture restarts a node that died, puts the good map back if it is not the one held,
  waits until no episode is in flight and resets every parameter a test may change, in setup
  and teardown, whether or not the test passed);
- ``make_stack``: a stack of the test's own, for tests that kill nodes, change the map or the
  policy, or need a planner that never had a map or a meta-reasoner.

Timing: the planner runs on the work clock (``clock: work``), so which step a decision lands
on does not depend on how loaded the machine is; waits are generous timeouts, never bounds on
speed (that is `metareason bench ros`).
"""
import math
import os
import signal
import time

import numpy as np
import pytest
import yaml

from _procs import children
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.data import SAMPLE_MAP
from metareason_ros.nodes import conversions as conv
from metareason_ros.testing import harness
from metareason_ros.nodes import protocol as proto

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config", "metareason.yaml")
MODELS = os.path.join(ROOT, "models")
RUNNING_TIME = 1.0
STEPS = 50
# The meta-reasoner runs a real model file (fixed time, as `metareason train` writes it) found
# by policy "auto" in a model directory of the test's own: stop step per w. Early steps: the
# stop's round trip has the rest of the running time to land in.
FIXED_TIME = {0.2: 40, 0.5: 20, 0.8: 10}
W = 0.8
PLANNER_PARAMS = {"running_time": RUNNING_TIME, "steps": STEPS, "phase1_time": 5.0,
                  "clock": "work", "map_wait_time": 60.0}
# What the shared stack's fixture puts back after every test (the settable parameters tests
# change); the meta-reasoner's w likewise.
PLANNER_RESET = {"planner": "RRTstar", "planner_params": "", "running_time": RUNNING_TIME,
                 "steps": STEPS, "phase1_time": 5.0, "goal_tolerance": 1.0}
MR_RESET = {"w": W}
# planner-only stacks: nothing stops their episodes early, so a short running time
SHORT = {"running_time": 0.3}
# the running times (s of work) of an episode that must outlast a parameter change or a second
# request: each next one only if the one before ended first (no bound on the machine's speed)
LONG_EPISODES = (5.0, 15.0, 45.0)
CALL_TIMEOUT = 300.0
WAIT = 120.0  # for a message that must come: generous, the machine is shared
STARTUP = 120.0

_RUN_DOMAIN = os.environ.get("ROS_DOMAIN_ID")  # conftest's, for this test process
_RUN_ENV = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
_TAKEN = set()


def new_domain() -> int:
    """A domain id no other stack of this run has had (harness.pick_domain_id, 30..90)."""
    for _ in range(10000):
        d = harness.pick_domain_id(30, 90)
        if d not in _TAKEN and str(d) != _RUN_DOMAIN:
            _TAKEN.add(d)
            return d
    raise RuntimeError("no unused ROS domain id left in 30..90")


def _restore_env():
    """harness.Monitor points this process's ROS env at its domain; put the run's back."""
    for k, v in _RUN_ENV.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="module")
def bundled():
    """The bundled sample map (1 m cells), its start and goal: the shared stack's map."""
    ws = Workspace.from_yaml(SAMPLE_MAP)
    with open(SAMPLE_MAP, encoding="utf-8") as f:
        meta = yaml.safe_load(f)
    return ws, tuple(meta["start"]), tuple(meta["goal"])


@pytest.fixture(scope="module")
def sample(bundled):
    """The sample map at 2 m cells (max-pooled: no wall gets thinner), same start and goal:
    the map of the tests' own stacks, whose collision structures build 8 times faster."""
    ws, start, goal = bundled
    occ = ws.occupied.reshape(ws.height // 2, 2, ws.width // 2, 2).any(axis=(1, 3))
    return Workspace(occ, 2.0 * ws.resolution, ws.origin_x, ws.origin_y), start, goal


def write_models(model_dir, steps=FIXED_TIME, under=""):
    """A fixed-time policy stopping at ``steps[w]`` for RRT*, in ``model_dir/under``."""
    from metareason_ros.core.policies.registry import save_policy
    from metareason_ros.core.policies.simple import FixedTimePolicy

    ws = sorted(steps)
    save_policy(FixedTimePolicy(ws, [steps[w] for w in ws]),
                os.path.join(model_dir, under, "policies", "RRTstar", "fixed_time.npz"),
                {"method": "fixed_time", "planner": "RRTstar", "w": ws})
    return model_dir


# the steps of a 2 s model set (models/budgets/2s) that stops elsewhere than the base set
FIXED_TIME_2S = {w: 2 * s for w, s in FIXED_TIME.items()}


class Stack:
    """A planner and/or a meta-reasoner on a domain of their own, and a monitor there.

    ``mr_params`` entries override the defaults; a value of None drops the parameter (the
    node's own default: e.g. model_dir None = the shipped models)."""

    def __init__(self, tmp, ws, *, planner=True, metareasoner=True, planner_params=None,
                 mr_params=None, message_format="auto"):
        os.makedirs(tmp, exist_ok=True)
        self.domain = new_domain()
        self.tmp, self.ws = tmp, ws
        map_params = {"map_image.resolution": ws.resolution,  # images of this map
                      "message_format": message_format}
        self.planner_params = {**PLANNER_PARAMS, **map_params, **(planner_params or {})}
        mr = {"policy": "auto", "w": W, **map_params, "model_dir": None, **(mr_params or {})}
        if "model_dir" not in (mr_params or {}):
            mr["model_dir"] = write_models(os.path.join(tmp, "models"))
        self.mr_params = {k: v for k, v in mr.items() if v is not None}
        self.planner = self.start("planner_node", self.planner_params) if planner else None
        self.mr = self.start("metareasoner_node", self.mr_params) if metareasoner else None
        try:
            self.mon = harness.Monitor(self.domain, "test_monitor",
                                       message_format=message_format)
        finally:
            _restore_env()

    def start(self, kind, params, name=None):
        return harness.start_node(kind, self.domain, params, params_file=CONFIG,
                                  log_path=os.path.join(self.tmp, f"{name or kind}.log"))

    def log(self, proc):
        return harness.read_log(proc)

    def logs(self):
        return "\n".join(f"--- {os.path.basename(p.log_path)}\n{self.log(p)[-3000:]}"
                         for p in (self.planner, self.mr) if p is not None)

    def ready(self, publish_map=True, since=None):
        """Until make_plan is offered and (publish_map) both nodes hold the sample map."""
        t0 = time.monotonic() if since is None else since
        if publish_map:
            self.mon.publish_map(self.ws)
        if self.planner is not None:
            assert self.mon.wait_service(STARTUP), self.logs()
            self.handshake()
            if publish_map:
                assert self.mon.wait_status("planner_node: map", "ready", STARTUP, since=t0), \
                    self.logs()
        if self.mr is not None and publish_map:
            assert self.mon.wait_status("metareasoner_node: map", "received", STARTUP,
                                        since=t0), self.logs()
        if self.mr is not None and self.planner is not None:
            mon = self.mon
            assert mon.wait_for(lambda: mon.node.count_publishers(proto.TOPIC_STOP) >= 1
                                and mon.node.count_subscribers(proto.TOPIC_PROFILE) >= 2,
                                WAIT), self.logs()

    def handshake(self):
        """Until one make_plan answer has come back. wait_for_service sees the server, but
        Fast DDS drops a response whose reader the server has not matched yet ("failed to send
        response (timeout)" in the node's log), which on a loaded machine can be the first
        call's. A request in another frame is answered at once (WRONG_FRAME), before any map
        or plan state is touched."""
        for _ in range(24):
            path, _ = self.mon.call(self.mon.request((1.0, 1.0, 0.0), (2.0, 2.0, 0.0),
                                                     frame_id="handshake"), timeout=5.0)
            if path is not None:
                return
        raise AssertionError("make_plan never answered\n" + self.logs())

    def set_parameters(self, node, values):
        """Monitor.set_parameters, again if the answer was lost as above (a set is idempotent)."""
        for _ in range(6):
            res = self.mon.set_parameters(node, values)
            if res is not None:
                return res
        return None

    def close(self):
        codes = {}
        for name in ("planner", "mr"):
            proc = getattr(self, name)
            if proc is not None:
                codes[name] = harness.stop_node(proc, signal.SIGINT)
        self.mon.close()
        return codes

    # -- for the shared stack's fixture
    def last_map_status(self, node):
        st = self.mon.statuses(f"{node}: map")
        return st[-1][1].message if st else ""

    def revive(self):
        """Restart a node that died; put the sample map back if a node does not hold it."""
        restarted = False
        for attr, kind, params in (("planner", "planner_node", self.planner_params),
                                   ("mr", "metareasoner_node", self.mr_params)):
            proc = getattr(self, attr)
            if proc is not None and proc.poll() is not None:
                setattr(self, attr, self.start(kind, params, name=f"{kind}_{time.time_ns()}"))
                restarted = True
        good = (self.last_map_status("planner_node").startswith("ready: ")
                and self.last_map_status("planner_node").endswith(" from map")
                and self.last_map_status("metareasoner_node").startswith("received ")
                and self.last_map_status("metareasoner_node").endswith(" from map"))
        if restarted or not good:
            self.ready()

    def idle(self) -> bool:
        """No episode in flight: every episode that was requested has ended."""
        def done():
            with self.mon.lock:
                req = {e["episode_id"] for _, e in self.mon.episodes if e["event"] == "request"}
                end = {e["episode_id"] for _, e in self.mon.episodes if e["event"] == "end"}
            return req <= end
        return self.mon.wait_for(done, CALL_TIMEOUT)

    def reset_parameters(self):
        assert self.set_parameters("planner_node", PLANNER_RESET) == \
            [(True, "")] * len(PLANNER_RESET)
        assert self.set_parameters("metareasoner_node", MR_RESET) == \
            [(True, "")] * len(MR_RESET)


@pytest.fixture(scope="module")
def shared_stack(bundled, tmp_path_factory):
    s = Stack(str(tmp_path_factory.mktemp("shared")), bundled[0])
    try:
        s.ready()
        yield s
    finally:
        s.close()


@pytest.fixture
def stack(shared_stack):
    """The shared stack, in the state every test of it expects, before and after."""
    s = shared_stack
    s.revive()
    assert s.idle(), "an episode of an earlier test is still running"
    s.reset_parameters()
    if s.mon._stop_pub is not None:
        s.mon.node.destroy_publisher(s.mon._stop_pub)
        s.mon._stop_pub = None
    yield s
    s.revive()
    assert s.idle(), "the test left an episode running"
    s.reset_parameters()


@pytest.fixture
def make_stack(sample, tmp_path):
    """make(**Stack kwargs, publish_map=True, ready=True): a stack of the test's own."""
    made = []

    def make(*, publish_map=True, ready=True, ws=None, **kw):
        s = Stack(str(tmp_path / f"stack{len(made)}"), sample[0] if ws is None else ws, **kw)
        made.append(s)
        if ready:
            s.ready(publish_map)
        return s

    yield make
    for s in made:
        s.close()


def _plan(stack, start, goal, **kw):
    t0 = time.monotonic()
    path, seconds = stack.mon.call(stack.mon.request(start, goal, **kw), timeout=CALL_TIMEOUT)
    assert path is not None, "make_plan did not answer"
    return path, seconds, t0


def _end(stack, since, episode_id=None):
    def find():
        ends = [e for t, e in stack.mon.episodes if t >= since and e["event"] == "end"
                and (episode_id is None or e["episode_id"] == episode_id)]
        return ends[-1] if ends else None
    end = stack.mon.wait_for(find, WAIT)
    assert end is not None, "no episode end"
    return end


def _arrival(stack, episode_id, event):
    """When the monitor received ``event`` of the episode (time.monotonic())."""
    with stack.mon.lock:
        return next(t for t, e in stack.mon.episodes
                    if e["episode_id"] == episode_id and e["event"] == event)


def _request_event(stack, since):
    req = stack.mon.wait_for(lambda: [e for t, e in stack.mon.episodes
                                      if t >= since and e["event"] == "request"], WAIT)
    assert req, "no episode request event"
    return req[0]["episode_id"]


def _episodes_since(stack, since):
    with stack.mon.lock:
        return {e["episode_id"] for t, e in stack.mon.episodes if t >= since}


def _failure(stack, since, code, source="make_plan"):
    """The planner's diagnostics status with this code after ``since`` (waits for it)."""
    def find():
        for _, st in stack.mon.statuses(f"planner_node: {source}", since):
            kv = {v.key: v.value for v in st.values}
            if kv.get("code") == code:
                return st
        return None
    st = stack.mon.wait_for(find, WAIT)
    assert st is not None, (code, [s.message for _, s in stack.mon.statuses(source, since)])
    return st


def _occupied_point(ws):
    col = int(np.argmax(ws.occupied.sum(axis=0)))  # inside the wall
    row = int(np.argmax(ws.occupied[:, col]))
    while not ws.occupied[row + 5, col]:
        row += 1
    x, y = ws.cell_to_world(col, row + 5)
    return float(x), float(y)


def _line(goal, start):
    return math.hypot(goal[0] - start[0], goal[1] - start[1])


# ----------------------------- the demo path, and parameters
def test_plan_profile_and_metareasoner_stop(stack, bundled):
    ws, start, goal = bundled
    path, seconds, t0 = _plan(stack, start, goal)
    assert path.poses, "no path"
    assert path.header.frame_id == "map"
    poses = conv.path_from_msg(path)
    assert poses[0] == pytest.approx(start, abs=1e-6)
    assert math.hypot(poses[-1][0] - goal[0], poses[-1][1] - goal[1]) <= 1.0
    end = _end(stack, t0)
    eid = end["episode_id"]
    events = stack.mon.episode_events(eid)
    assert set(events) == {"request", "start", "end"}
    assert events["start"]["start"] == pytest.approx(start) and events["start"]["goal"] == \
        pytest.approx(goal)
    # profile: steps 0..k, each once, for T = STEPS, costs never rising, times in step order
    samples = stack.mon.wait_for(lambda: (lambda s: s if len(s) == end["stop_step"] + 1
                                          else None)(stack.mon.samples(eid)), WAIT)
    assert samples, (end, len(stack.mon.samples(eid)))
    steps = [s.step for s in samples]
    assert steps == list(range(end["stop_step"] + 1))
    assert all(s.steps == STEPS and s.running_time_s == RUNNING_TIME for s in samples)
    assert samples[0].cost == pytest.approx(end["first_cost"]) and samples[0].time_s == 0.0
    costs = [s.cost for s in samples]
    assert all(b <= a + 1e-9 for a, b in zip(costs, costs[1:]))
    times = [s.time_s for s in samples]
    dt = RUNNING_TIME / STEPS
    assert all(t >= i * dt - 1e-9 for i, t in enumerate(times)) and times == sorted(times)
    # the meta-reasoner answered the steps and stopped at its step, before the running time
    decisions = stack.mon.wait_for(lambda: stack.mon.decisions_for(eid), WAIT)
    first_stop = next(d for d in decisions if d.stop)
    assert first_stop.step == FIXED_TIME[W]
    assert all(not d.stop for d in decisions if d.step < first_stop.step)
    assert end["stop_reason"] == "metareasoner" and end["decision_step"] == first_stop.step
    assert first_stop.step <= end["stop_step"] < STEPS
    # the policy came from the model file, found by "auto"
    config = [s for _, s in stack.mon.statuses("metareasoner_node: config")]
    assert config and config[-1].message.startswith("policy fixed_time")
    # the normaliser used the map (grid geodesic > straight line) and q is in [0, 1]
    assert first_stop.predicted_optimum > _line(goal, start)
    assert all(0.0 <= d.q <= 1.0 for d in decisions)


def test_rviz_goal_pose_plans_from_the_initial_pose_onto_plan(stack, bundled):
    """metareason/goal_pose (RViz's "2D Goal Pose" remapped) plans from the last initialpose
    and publishes the plan on metareason/plan; a goal before any start is refused, unpublished."""
    from geometry_msgs.msg import PoseWithCovarianceStamped

    ws, start, goal = bundled
    mon = stack.mon
    assert mon.wait_for(lambda: mon.goal_pub.get_subscription_count() >= 1
                        and mon.initial_pose_pub.get_subscription_count() >= 1, WAIT)
    initial = PoseWithCovarianceStamped()
    initial.header.frame_id = "map"
    initial.pose.pose = conv.xyyaw_to_pose(*start)
    mon.initial_pose_pub.publish(initial)  # "2D Pose Estimate", then "2D Goal Pose"
    # initialpose and goal_pose are two topics: DDS orders neither against the other, so while
    # the planner answers that it has no start yet, the goal is sent again
    plan, t_goal = None, None
    for _ in range(50):
        t_goal = time.monotonic()
        mon.goal_pub.publish(conv.pose_stamped(*goal, frame_id="map"))
        def failed():
            return [st for _, st in mon.statuses("planner_node: goal_pose", t_goal)
                    if st.message.startswith("START_INVALID")]
        got = mon.wait_for(lambda: [p for t, p in mon.plans if t >= t_goal] or failed(),
                           CALL_TIMEOUT)
        assert got, "neither a plan nor a failure for the goal"
        plans = [p for t, p in mon.plans if t >= t_goal]
        if plans:
            plan = plans[-1]
            break
        assert "no start for goal_pose" in failed()[0].message  # the only way it may fail
        time.sleep(0.1)
    assert plan is not None, "the initial pose never reached the planner"
    poses = conv.path_from_msg(plan)
    assert poses[0] == pytest.approx(start, abs=1e-6) and plan.header.frame_id == "map"
    end = _end(stack, t_goal)
    assert end["source"] == "goal_pose" and end["stop_reason"] == "metareasoner"
    assert end["start"] == pytest.approx(start)


def test_parameter_change_takes_effect_at_the_next_episode(stack, bundled):
    ws, start, goal = bundled
    # a long episode (the stop at step 10 of its running time's work) during which w changes.
    # How long the change takes is the machine's business: an episode that ended before it
    # landed proves nothing and runs again with a longer running time (LONG_EPISODES)
    for running_time in LONG_EPISODES:
        assert stack.set_parameters("planner_node", {"running_time": running_time}) == \
            [(True, "")]
        assert stack.set_parameters("metareasoner_node", {"w": W}) == [(True, "")]
        t0 = time.monotonic()
        fut = stack.mon.call_async(stack.mon.request(start, goal))
        eid = _request_event(stack, t0)
        assert stack.mon.wait_for(lambda: len(stack.mon.decisions_for(eid)) >= 1, WAIT)
        assert stack.set_parameters("metareasoner_node", {"w": 0.5}) == [(True, "")]
        t_set = time.monotonic()
        bad = stack.set_parameters("metareasoner_node", {"w": 1.5})
        assert bad and not bad[0][0] and "Parameter w out of range" in bad[0][1]
        assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
        end = _end(stack, t0, eid)
        if _arrival(stack, eid, "end") > t_set:  # the change landed mid-episode
            break
    else:
        pytest.fail(f"every episode ({LONG_EPISODES} s) ended before the change landed")
    assert end["decision_step"] == FIXED_TIME[W]  # this episode: as it began
    assert stack.set_parameters("planner_node", {"running_time": RUNNING_TIME}) == \
        [(True, "")]
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    assert _end(stack, t1)["decision_step"] == FIXED_TIME[0.5]  # the next one


# ----------------------------- faults
def test_a_crashed_planning_worker_fails_one_request_and_is_replaced(make_stack, sample):
    ws, start, goal = sample
    stack = make_stack(planner_params={"running_time": 3.0})  # killed well inside phase 2
    workers = children(stack.planner.pid)
    assert len(workers) == 1, workers  # planning runs in a process of its own
    t0 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    eid = _request_event(stack, t0)
    assert stack.mon.wait_for(lambda: len(stack.mon.samples(eid)) >= 2, WAIT)
    os.kill(workers[0], signal.SIGKILL)  # as if OMPL had crashed mid-plan
    assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
    assert not fut.result().plan.poses
    st = _failure(stack, t0, "PLANNER_CRASHED")
    assert "exit code -9" in st.message and st.level == st.ERROR
    end = _end(stack, t0, eid)
    assert end["status"] == "failed" and end["stop_reason"] == "PLANNER_CRASHED"
    # the node lives on: the next request starts a new worker, rebuilds the map, plans
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    assert _end(stack, t1)["status"] == "solved"
    assert stack.planner.poll() is None
    new = children(stack.planner.pid)
    assert len(new) == 1 and new != workers
    assert "map rebuilt in the new planning worker" in stack.log(stack.planner)


def test_metareasoner_killed_mid_episode(make_stack, sample):
    """The planner does not wait for a meta-reasoner that died: it plans to its running time,
    answers, and says the meta-reasoner answered only some steps."""
    ws, start, goal = sample
    # "none" never stops: the episode can only end by its running time, killed or not. An
    # episode that ended before the kill was done proves nothing: again, on a stack of its own,
    # with a longer running time (LONG_EPISODES)
    for running_time in LONG_EPISODES:
        stack = make_stack(planner_params={"running_time": running_time},
                           mr_params={"policy": "none"})
        t0 = time.monotonic()
        fut = stack.mon.call_async(stack.mon.request(start, goal))
        eid = _request_event(stack, t0)
        assert stack.mon.wait_for(lambda: len(stack.mon.decisions_for(eid)) >= 3, WAIT)
        stack.mr.kill()
        stack.mr.wait(30)
        t_kill = time.monotonic()
        assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
        assert fut.result().plan.poses, stack.log(stack.planner)[-3000:]
        end = _end(stack, t0, eid)
        if _arrival(stack, eid, "end") > t_kill:  # the kill came mid-episode
            break
    else:
        pytest.fail(f"every episode ({LONG_EPISODES} s) ended before the kill")
    assert end["stop_reason"] == "running_time" and end["stop_step"] == STEPS
    answered = end["decisions"]
    # the monitor saw at least 3 decisions before the kill; the planner may have got fewer of
    # them (a killed publisher's last samples in flight are lost), never all
    assert 1 <= answered < STEPS + 1
    assert (f"episode {eid}: the meta-reasoner answered {answered} of {STEPS + 1} steps"
            in stack.log(stack.planner))


def test_bad_requests_get_an_empty_path_and_the_reason(stack, bundled):
    ws, start, goal = bundled
    occ = _occupied_point(ws)
    xmax = ws.bounds[2]
    cases = [
        ("START_INVALID", (math.nan, start[1], start[2]), goal, {}),
        ("GOAL_INVALID", start, (goal[0], goal[1], math.inf), {}),
        ("START_OUTSIDE_MAP", (-20.0, start[1], 0.0), goal, {}),
        ("GOAL_OUTSIDE_MAP", start, (xmax + 5.0, goal[1], 0.0), {}),
        ("START_OCCUPIED", (occ[0], occ[1], 0.0), goal, {}),
        ("GOAL_OCCUPIED", start, (occ[0], occ[1], 0.0), {}),
        ("WRONG_FRAME", start, goal, {"frame_id": "odom"}),
        ("WRONG_FRAME", start, goal, {"goal_frame": "base_link"}),
    ]
    t_start = time.monotonic()
    for code, s, g, kw in cases:
        path, seconds, t0 = _plan(stack, s, g, **kw)
        assert not path.poses, code
        assert path.header.frame_id == "map"
        st = _failure(stack, t0, code)
        assert code in st.message and st.level == st.ERROR
    log = stack.log(stack.planner)
    assert "START_OCCUPIED" in log and "WRONG_FRAME" in log
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    good = _end(stack, t1)["episode_id"]
    # nothing was planned for the bad ones: the good request's is the only episode (its events
    # come after any earlier episode's on the same topic)
    assert _episodes_since(stack, t_start) == {good}


def test_bad_maps_are_rejected_with_the_field_and_a_good_one_restores(make_stack, sample):
    ws, start, goal = sample
    stack = make_stack(metareasoner=False, planner_params=SHORT)
    good = conv.workspace_to_occupancy_grid(ws, "map")
    for mutate, code_text in [
        (lambda m: setattr(m, "data", list(m.data)[:-7]), "data: length"),
        (lambda m: setattr(m.info, "resolution", 0.0), "info.resolution"),
        (lambda m: setattr(m.header, "frame_id", "odom"), "header.frame_id"),
    ]:
        bad = conv.workspace_to_occupancy_grid(ws, "map")
        mutate(bad)
        t0 = time.monotonic()
        stack.mon.publish_raw_map(bad)
        st = stack.mon.wait_status("planner_node: map", "INVALID_MAP", WAIT, since=t0)
        assert st is not None and code_text in st.message
        path, _, t1 = _plan(stack, start, goal)
        assert not path.poses
        assert code_text in _failure(stack, t1, "INVALID_MAP").message
        assert not _episodes_since(stack, t1)  # nothing planned on a rejected map
    # the same map as an occupancy image (map_image path), then again as the grid
    t0 = time.monotonic()
    stack.mon.image_pub.publish(conv.workspace_to_image(ws))
    assert stack.mon.wait_status("planner_node: map", "from map_image", WAIT, since=t0)
    path, _, _ = _plan(stack, start, goal)
    assert path.poses
    t0 = time.monotonic()
    stack.mon.publish_raw_map(good)
    assert stack.mon.wait_status("planner_node: map", "ready: 250x250@2 from map", WAIT,
                                 since=t0)


def test_two_concurrent_requests_one_is_busy(stack, bundled):
    ws, start, goal = bundled
    # a long first episode (the stop at step 10 of its running time's work): the second request
    # is sent while it runs, and is answered BUSY at once, not queued behind it. A first
    # episode that ended before the second request arrived (the second then plans) proves
    # nothing and runs again with a longer running time (LONG_EPISODES)
    for running_time in LONG_EPISODES:
        assert stack.set_parameters("planner_node", {"running_time": running_time}) == \
            [(True, "")]
        t0 = time.monotonic()
        first = stack.mon.call_async(stack.mon.request(start, goal))
        eid = _request_event(stack, t0)
        second = stack.mon.call_async(stack.mon.request(start, goal))
        assert stack.mon.wait_for(second.done, CALL_TIMEOUT)
        t_busy = time.monotonic()
        if not second.result().plan.poses:  # answered while the first one held the planner
            break
        assert stack.mon.wait_for(first.done, CALL_TIMEOUT) and stack.idle()
    else:
        pytest.fail(f"every first episode ({LONG_EPISODES} s) ended before the second request")
    st = _failure(stack, t0, "BUSY")
    assert "one plan at a time" in st.message and st.level == st.WARN
    assert stack.mon.wait_for(first.done, CALL_TIMEOUT)
    assert first.result().plan.poses
    assert _arrival(stack, eid, "end") > t_busy  # answered while the first one ran
    assert _episodes_since(stack, t0) == {eid}  # the busy one was never planned
    path, _, _ = _plan(stack, start, goal)  # and the node is free again
    assert path.poses


def test_invalid_planner_parameters_are_rejected(stack, tmp_path):
    bad = stack.set_parameters("planner_node", {"planner": "RRTfoo"})
    assert bad and not bad[0][0] and "RRTfoo" in bad[0][1]
    bad = stack.set_parameters("planner_node", {"planner_params": "rangee=3"})
    assert bad and not bad[0][0] and "rangee" in bad[0][1]
    bad = stack.set_parameters("planner_node", {"running_time": -1.0})
    assert bad and not bad[0][0] and "running_time" in bad[0][1]
    bad = stack.set_parameters("planner_node", {"clock": "sundial"})
    assert bad and not bad[0][0] and "clock" in bad[0][1]
    bad = stack.set_parameters("planner_node", {"frame_id": "odom"})
    assert bad and not bad[0][0]  # read-only
    ok = stack.set_parameters("planner_node", {"running_time": RUNNING_TIME})
    assert ok == [(True, "")]
    # at start-up: exit 2 with the reason, no traceback (on a domain of their own)
    domain = new_domain()
    cases = (({"running_time": -1.0}, "running_time"), ({"planner": "RRTfoo"}, "RRTfoo"))
    procs = [harness.start_node("planner_node", domain, params,
                                log_path=str(tmp_path / f"bad_{text}.log"))
             for params, text in cases]
    for proc, (params, text) in zip(procs, cases):
        assert proc.wait(STARTUP) == 2
        out = harness.read_log(proc)
        assert text in out and "Traceback" not in out, out


@pytest.mark.parametrize("node", ["planner_node", "metareasoner_node"])
def test_bad_map_image_parameters_are_rejected_naming_the_parameter(stack, tmp_path, node):
    cases = [({"map_image.mode": "fancy"}, "map_image.mode"),
             ({"map_image.origin": [0.0, 0.0, 0.5]}, "map_image.origin"),
             ({"map_image.free_thresh": 0.9}, "map_image.free_thresh"),
             ({"map_image.resolution": 0.0}, "map_image.resolution")]
    for values, name in cases:
        res = stack.set_parameters(node, values)
        assert res and not res[0][0] and name in res[0][1], (values, res)
    # at start-up: exit 2 naming the parameter, no traceback
    domain = new_domain()
    procs = [harness.start_node(node, domain, {"policy": "fraction", **values}
                                if node == "metareasoner_node" else values,
                                log_path=str(tmp_path / f"{node}_{i}.log"))
             for i, (values, _) in enumerate(cases)]
    for proc, (values, name) in zip(procs, cases):
        assert proc.wait(STARTUP) == 2, harness.read_log(proc)[-2000:]
        out = harness.read_log(proc)
        assert name in out and "Traceback" not in out, out


def test_metareasoner_fails_fast_on_a_bad_model_file(tmp_path):
    from _payloads import cnn_files, policy_npz

    good = write_models(str(tmp_path / "good"))
    with open(os.path.join(good, "policies", "RRTstar", "fixed_time.npz"), "rb") as f:
        data = f.read()
    corrupt = tmp_path / "policies" / "RRTstar" / "dos.npz"
    corrupt.parent.mkdir(parents=True)
    corrupt.write_bytes(data[:len(data) // 2])  # a truncated copy of a good file
    missing = str(tmp_path / "policies" / "RRTstar" / "rnn.npz")
    # model files that carry a pickle payload: refused, and the payload never runs
    marker = tmp_path / "payload_ran"
    pickled_policy = policy_npz(tmp_path / "pickled" / "policies" / "RRTstar" / "dos.npz",
                                marker)
    pickled_cnn = cnn_files(tmp_path / "pickled_cnn", marker)
    cases = [({"policy": "rnn", "model_dir": str(tmp_path)}, missing, "no such file"),
             ({"policy": "auto", "model_dir": str(tmp_path)}, str(corrupt), "corrupt"),
             ({"policy": "fraction", "model_dir": str(tmp_path), "normaliser": "cnn"},
              str(tmp_path / "normaliser" / "cnn"), "no "),
             ({"policy": "fraction", "footprint": [0.0, 0.0, 1.0, 0.0]}, "footprint",
              "at least 3"),
             # the shipped CNN learned the L shape: refused by name for another robot
             ({"policy": "fraction", "normaliser": "cnn",
               "footprint": [-0.25, -0.2, 0.25, -0.2, 0.25, 0.2, -0.25, 0.2]},
              "normaliser 'cnn'", "not of this robot's"),
             ({"policy": "dos", "model_dir": str(tmp_path / "pickled")}, pickled_policy,
              "without pickle"),
             ({"policy": "fraction", "normaliser": "cnn",
               "model_dir": str(tmp_path / "pickled_cnn")}, pickled_cnn,
              "cannot load the weights")]
    domain = new_domain()
    procs = [harness.start_node("metareasoner_node", domain, params,
                                log_path=str(tmp_path / f"mr_{i}.log"))
             for i, (params, _, _) in enumerate(cases)]  # in parallel: each imports torch
    # the params file's wildcard section reaches the node (a bad footprint there stops it)
    wildcard = tmp_path / "wildcard.yaml"
    wildcard.write_text("/**:\n  ros__parameters:\n    footprint: [0.0, 0.0, 1.0, 0.0]\n")
    procs.append(harness.start_node("metareasoner_node", domain, {"policy": "fraction"},
                                    params_file=str(wildcard),
                                    log_path=str(tmp_path / "mr_wildcard.log")))
    cases.append(({}, "footprint", "at least 3"))
    for proc, (params, path, text) in zip(procs, cases):
        assert proc.wait(STARTUP) == 2
        out = harness.read_log(proc)
        assert path in out and text in out and "Traceback" not in out, out
    assert not marker.exists(), "a model file's pickle payload ran"


def test_shipped_params_file_reaches_a_namespaced_node(make_stack, tmp_path):
    """The params file's node sections are keyed /**/<node>: a node under a namespace (the launch
    file's namespace:=robot1) still gets them (a plain 'metareasoner_node:' key would not match
    /robot1/metareasoner_node and the edited values would silently be the defaults)."""
    stack = make_stack(planner=False, metareasoner=False, ready=False)  # a monitor alone
    cfg = yaml.safe_load(open(CONFIG, encoding="utf-8"))
    cfg["/**/metareasoner_node"]["ros__parameters"].update(
        {"levels": 17, "policy": "fraction", "normaliser": "straight_line"})
    edited = tmp_path / "robot1.yaml"
    edited.write_text(yaml.safe_dump(cfg))
    t0 = time.monotonic()
    proc = harness.start_node("metareasoner_node", stack.domain, params_file=str(edited),
                              namespace="/robot1", log_path=str(tmp_path / "mr_robot1.log"))
    try:
        def config():
            for t, arr in stack.mon.diagnostics:
                for st in arr:
                    values = {kv.key: kv.value for kv in st.values}
                    if t >= t0 and st.name == "metareasoner_node: config" \
                            and values.get("levels") == "17":
                        return st, values
            return None
        got = stack.mon.wait_for(config, STARTUP)
        assert got is not None, harness.read_log(proc)[-3000:]
        st, values = got
        assert st.message == "policy fraction, normaliser straight_line"
        assert stack.mon.wait_for(lambda: ("metareasoner_node", "/robot1") in
                                  stack.mon.node.get_node_names_and_namespaces(), WAIT)
    finally:
        code = harness.stop_node(proc)
    assert code == 0  # SIGINT: a clean exit


def test_without_metareasoner_and_with_stale_decisions(make_stack, sample):
    """Arrays format (the compatibility option), where a decision can also be malformed."""
    ws, start, goal = sample
    stack = make_stack(metareasoner=False, planner_params=SHORT, message_format="arrays")
    assert stack.mon.node.count_publishers(proto.TOPIC_STOP) == 0
    path, _, t0 = _plan(stack, start, goal)
    assert path.poses
    first = _end(stack, t0)
    assert first["stop_reason"] == "running_time" and first["stop_step"] == STEPS
    log = stack.log(stack.planner)
    assert log.count("no meta-reasoner") == 1
    # decisions that must not stop the current episode: an earlier episode's, a future step's,
    # an unknown episode's, a malformed one, a duplicate of the earlier episode's
    pub = stack.mon.stop_publisher()
    assert stack.mon.wait_for(lambda: pub.get_subscription_count() >= 1, WAIT)
    t1 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    eid = _request_event(stack, t1)
    assert eid != first["episode_id"]
    assert stack.mon.wait_for(lambda: len(stack.mon.samples(eid)) >= 3, WAIT)
    malformed = proto.decision_msg(eid, 1, True)
    malformed.data = [float(eid), 1.0]
    for msg in (proto.decision_msg(first["episode_id"], 1, True),
                proto.decision_msg(first["episode_id"], 1, True),
                proto.decision_msg(eid, STEPS, True),
                proto.decision_msg(eid + 1000, 1, True),
                malformed):
        pub.publish(msg)
    assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
    assert fut.result().plan.poses
    end = _end(stack, t1, eid)
    assert end["stop_reason"] == "running_time" and end["stop_step"] == STEPS
    log = stack.mon.wait_for(lambda: (lambda text: text if "malformed decision" in text
                                      else None)(stack.log(stack.planner)), WAIT)
    assert log and "ignored a decision for step 50" in log
    assert "ignored a malformed decision: decision: expected 6 values" in log
    # the stop publisher made the planner think a meta-reasoner is there: warned once only
    assert log.count("no meta-reasoner") == 1


def test_metareasoner_started_after_the_planner_and_map(make_stack, sample):
    ws, start, goal = sample
    stack = make_stack(metareasoner=False)
    t0 = time.monotonic()
    stack.mr = stack.start("metareasoner_node", stack.mr_params, name="metareasoner_node_late")
    # the map is transient-local: the late meta-reasoner still gets it
    assert stack.mon.wait_status("metareasoner_node: map", "received", STARTUP, since=t0), \
        stack.log(stack.mr)[-3000:]
    mon = stack.mon
    assert mon.wait_for(lambda: mon.node.count_publishers(proto.TOPIC_STOP) >= 1
                        and mon.node.count_subscribers(proto.TOPIC_PROFILE) >= 2, WAIT)
    # The planner discovers the new participant on its own schedule (slower under load): an
    # episode that begins before it has matched the meta-reasoner runs to its running time.
    # A later one is stopped by it.
    ends = []
    for _ in range(10):
        path, _, t1 = _plan(stack, start, goal)
        assert path.poses
        ends.append(_end(stack, t1))
        if ends[-1]["stop_reason"] == "metareasoner":
            break
    assert ends[-1]["stop_reason"] == "metareasoner", ends
    assert all(e["stop_reason"] == "running_time" for e in ends[:-1]), ends
    # The first episode it stops may have begun while the two were still matching (its first
    # profile steps lost): it stops at the first step it saw at or after the policy's. The
    # next one is seen whole.
    assert ends[-1]["decision_step"] >= FIXED_TIME[W], ends
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    end = _end(stack, t1)
    assert end["stop_reason"] == "metareasoner" and end["decision_step"] == FIXED_TIME[W], end
    decisions = stack.mon.decisions_for(end["episode_id"])
    assert decisions and decisions[0].predicted_optimum > _line(goal, start)  # on the map


def test_metareasoner_reads_the_planners_map_inputs_and_rejects_the_same_bad_maps(make_stack,
                                                                                 sample):
    """The normaliser's map: bad grids (and a map in another frame) are rejected by both nodes
    naming the same field; an occupancy image on map_image reaches the meta-reasoner too."""
    ws, start, goal = sample
    stack = make_stack()
    mon = stack.mon
    for mutate, code_text in [
        (lambda m: setattr(m, "data", list(m.data)[:-7]), "data: length"),
        (lambda m: setattr(m.header, "frame_id", "odom"), "header.frame_id"),
    ]:
        bad = conv.workspace_to_occupancy_grid(ws, "map")
        mutate(bad)
        t0 = time.monotonic()
        mon.publish_raw_map(bad)
        for node in ("planner_node", "metareasoner_node"):
            st = mon.wait_status(f"{node}: map", "INVALID_MAP", WAIT, since=t0)
            assert st is not None and code_text in st.message, (node, code_text)
    t0 = time.monotonic()
    mon.image_pub.publish(conv.workspace_to_image(ws))  # read with the map_image.* parameters
    st = mon.wait_status("metareasoner_node: map", "from map_image", WAIT, since=t0)
    assert st is not None and f"received {ws.width}x{ws.height}@2 " in st.message
    assert mon.wait_status("planner_node: map", "from map_image", WAIT, since=t0)
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    decisions = mon.decisions_for(_end(stack, t1)["episode_id"])
    assert decisions and decisions[0].predicted_optimum > _line(goal, start)  # not none


# ----------------------------- error codes that need a planner of their own
def test_no_map_yet_is_no_map(make_stack, sample):
    ws, start, goal = sample
    stack = make_stack(metareasoner=False, publish_map=False, planner_params=SHORT)
    path, _, t0 = _plan(stack, start, goal)
    assert not path.poses and path.header.frame_id == "map"
    st = _failure(stack, t0, "NO_MAP")
    assert "no map received yet on 'map' or 'map_image'" in st.message
    assert st.level == st.ERROR
    assert "make_plan request 2 failed: NO_MAP" in stack.log(stack.planner)  # 1: handshake
    assert not _episodes_since(stack, 0.0)  # nothing planned
    # and the first map ends it
    t1 = time.monotonic()
    stack.mon.publish_map(ws)
    assert stack.mon.wait_status("planner_node: map", "ready", STARTUP, since=t1)
    path, _, _ = _plan(stack, start, goal)
    assert path.poses


def test_no_route_is_no_valid_path(make_stack, sample):
    """A map whose wall has no passage: no first solution within phase1_time (of work), and the
    goal is not connected to the start, so NO_VALID_PATH (not TIMEOUT), an episode that ends
    without a start, and no profile."""
    ws, start, goal = sample
    stack = _closed_stack(make_stack, ws, phase1_time=0.3)
    path, _, t1 = _plan(stack, start, goal)
    assert not path.poses
    st = _failure(stack, t1, "NO_VALID_PATH")
    assert "no path exists" in st.message and st.level == st.ERROR
    end = _end(stack, t1)
    assert end["status"] == "no_solution" and end["stop_reason"] == "no_route"
    assert set(stack.mon.episode_events(end["episode_id"])) == {"request", "end"}
    assert not stack.mon.samples(end["episode_id"])


def _closed_stack(make_stack, ws, phase1_time: float):
    """A planner alone (no meta-reasoner) on the map with its wall's two passages closed: start
    and goal free, no route between; returned once the planner says the map is ready."""
    occ = ws.occupied.copy()
    cols = np.flatnonzero(occ.any(axis=0))
    occ[:, cols.min():cols.max() + 1] = True
    stack = make_stack(metareasoner=False, publish_map=False,
                       planner_params={"phase1_time": phase1_time})
    t0 = time.monotonic()
    stack.mon.publish_map(Workspace(occ, ws.resolution, ws.origin_x, ws.origin_y))
    assert stack.mon.wait_status("planner_node: map", "ready", STARTUP, since=t0), stack.logs()
    return stack


def test_sigterm_before_a_first_solution_is_canceled(make_stack, sample):
    """A plan still in phase 1 (no route: it would search its 600 s of work) when SIGTERM
    comes: answered at once with an empty path and CANCELED, and the node exits 0."""
    ws, start, goal = sample
    stack = _closed_stack(make_stack, ws, phase1_time=600.0)
    t1 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    eid = _request_event(stack, t1)
    assert harness.stop_node(stack.planner, signal.SIGTERM, timeout=60.0) == 0
    assert stack.mon.wait_for(fut.done, WAIT)
    assert not fut.result().plan.poses
    st = _failure(stack, t1, "CANCELED")
    assert "planning was stopped before a first solution" in st.message
    end = _end(stack, t1, eid)
    assert end["status"] == "no_solution" and end["stop_reason"] == "stopped_in_phase1"
    out = stack.log(stack.planner)
    assert "Traceback" not in out and "shutting down" in out


def test_metareasoner_survives_malformed_messages_and_says_why(make_stack, sample):
    """On the arrays (compatibility) format, where a message can be short or carry NaN ids."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from std_msgs.msg import Float64MultiArray

    ws, start, goal = sample
    stack = make_stack(message_format="arrays")
    mon = stack.mon
    prof_pub = mon.node.create_publisher(Float64MultiArray, proto.TOPIC_PROFILE,
                                         proto.PROFILE_QOS)
    ep_pub = mon.node.create_publisher(DiagnosticStatus, proto.TOPIC_EPISODE, proto.EPISODE_QOS)
    assert mon.wait_for(lambda: prof_pub.get_subscription_count() >= 2  # mr + monitor
                        and ep_pub.get_subscription_count() >= 2, WAIT)
    short = Float64MultiArray()
    short.data = [1.0, 2.0, 3.0]
    nan_id = proto.profile_msg(7, 0, STEPS, 0.0, 10.0, 10.0, 1.0)
    nan_id.data = [math.nan] + list(nan_id.data)[1:]
    wrong_name = proto.episode_msg("request", {"episode_id": 5})
    wrong_name.name = "somebody/else"
    no_id = DiagnosticStatus(name=proto.EPISODE_NAME, message="request")
    fake = 424242  # an episode whose start carries no usable first cost or steps
    fake_request = proto.episode_msg("request", {"episode_id": fake, "start": "a b c",
                                                 "goal": (1.0, 2.0)})
    fake_start = proto.episode_msg("start", {"episode_id": fake})
    fake_start.values = list(fake_start.values) + [KeyValue(key="first_cost", value="abc"),
                                                   KeyValue(key="steps", value="x")]
    for msg in (short, nan_id):
        prof_pub.publish(msg)
    for msg in (wrong_name, no_id, fake_request, fake_start):
        ep_pub.publish(msg)
    expected = ["ignored a profile message: profile sample: expected 7 values",
                "ignored a profile message: profile sample: episode_id, step and steps must be "
                "finite",
                "ignored an episode message: episode: status name is 'somebody/else'",
                "ignored an episode message: episode: no episode_id",
                f"episode {fake}: start without first_cost/steps"]
    log = mon.wait_for(lambda: (lambda text: text if all(e in text for e in expected)
                                else None)(stack.log(stack.mr)), WAIT)
    assert log, [e for e in expected if e not in stack.log(stack.mr)]
    assert "Traceback" not in log
    assert not [d for d in mon.decisions if d[1].episode_id in (fake, 7)]  # nothing decided
    # alive, and the next real episode is stopped by it at its step
    assert stack.mr.poll() is None
    path, _, t0 = _plan(stack, start, goal)
    assert path.poses
    end = _end(stack, t0)
    assert end["stop_reason"] == "metareasoner" and end["decision_step"] == FIXED_TIME[W]


# ----------------------------- the main job with the shipped models
def test_shipped_models_plan_inside_the_nodes(make_stack, bundled):
    """The package's models/ (found by default): the DOS policy and the CNN normaliser run in
    the meta-reasoner process; its predicted optimum is the CNN's on this map, and its decisions
    are the DOS policy's on the profile the planner published."""
    from metareason_ros.core.normalise.named import load_normaliser
    from metareason_ros.core.policies import EpisodeContext, load_policy_for

    ws, start, goal = bundled  # the bundled sample map, as `metareason demo` publishes it
    stack = make_stack(ws=ws, mr_params={"model_dir": None, "policy": "auto",
                                         "normaliser": "auto"})
    config = [s for _, s in stack.mon.statuses("metareasoner_node: config")]
    assert config, stack.logs()
    cfg = {kv.key: kv.value for kv in config[-1].values}
    assert config[-1].message == "policy dos, normaliser cnn", cfg
    assert config[-1].level == config[-1].OK, cfg  # not WARN: no built-in stand-in runs
    assert cfg["model_dir"] == MODELS
    path, _, t0 = _plan(stack, start, goal)
    assert path.poses
    end = _end(stack, t0)
    eid = end["episode_id"]
    ep = stack.mon.wait_for(lambda: [s for _, s in stack.mon.statuses(
        "metareasoner_node: episode") if {kv.key: kv.value for kv in s.values}.get(
        "episode_id") == str(eid)], WAIT)
    assert ep, stack.logs()
    info = {kv.key: kv.value for kv in ep[-1].values}
    assert info["policy"] == "dos" and info["normaliser"] == "cnn"
    assert info["normaliser_method"] == "cnn"  # the CNN predicted, no fallback
    assert "auto: chose 'dos'" in info["policy_note"]
    # the CNN's prediction for this map, start and goal, as this process makes it
    cnn = load_normaliser("cnn", MODELS)
    events = stack.mon.episode_events(eid)
    # the planner names its map by its obstacles' hash: the one this process computes
    assert events["request"]["map_fingerprint"] == ws.fingerprint()
    predicted = cnn.predict(ws, events["request"]["start"], events["request"]["goal"])
    decisions = stack.mon.wait_for(lambda: stack.mon.decisions_for(eid), WAIT)
    assert decisions[0].predicted_optimum == pytest.approx(predicted, rel=1e-5)
    assert predicted != pytest.approx(_line(goal, start), rel=1e-3)  # not the straight line
    # replay the published profile through the shipped DOS policy: the same decisions
    samples = stack.mon.wait_for(lambda: (lambda s: s if len(s) == end["stop_step"] + 1
                                          else None)(stack.mon.samples(eid)), WAIT)
    assert samples
    policy = load_policy_for(MODELS, "dos", "RRTstar", W)
    policy.reset(EpisodeContext(w=W, predicted_optimum=decisions[0].predicted_optimum,
                                first_cost=events["start"]["first_cost"], steps=STEPS,
                                levels=30, running_time=RUNNING_TIME))
    by_step = {d.step: d.stop for d in decisions}
    replay, stopped = {}, False
    for s in samples:
        if s.step not in by_step:
            continue
        stopped = stopped or bool(policy.decide(s.step, s.cost))
        replay[s.step] = stopped
    assert replay == {k: by_step[k] for k in replay} and len(replay) == len(by_step)
    if end["stop_reason"] == "metareasoner":
        assert end["decision_step"] == min(k for k, v in by_step.items() if v)
    else:  # no stop before the end; one for the last step itself comes after the run ended
        assert end["stop_reason"] == "running_time"
        stops = [k for k, v in by_step.items() if v]
        assert not stops or min(stops) == end["stop_step"], (stops, end["stop_step"])


def _episode_info(stack, eid) -> dict:
    """The meta-reasoner's /diagnostics status of episode ``eid``, as a dict."""
    ep = stack.mon.wait_for(lambda: [s for _, s in stack.mon.statuses(
        "metareasoner_node: episode") if {kv.key: kv.value for kv in s.values}.get(
        "episode_id") == str(eid)], WAIT)
    assert ep, stack.logs()
    return {kv.key: kv.value for kv in ep[-1].values}


def test_an_episode_is_decided_by_the_models_of_its_budget(make_stack, sample, tmp_path):
    """<model_dir>/budgets/<b>s holds the models for a b s budget: an episode that runs b s is
    decided by them, one of another budget by the model_dir's own."""
    _, start, goal = sample
    models = write_models(str(tmp_path / "models"))
    write_models(models, FIXED_TIME_2S, os.path.join("budgets", "2s"))
    stack = make_stack(mr_params={"model_dir": models}, planner_params={"running_time": 2.0})
    path, _, t0 = _plan(stack, start, goal)
    assert path.poses
    end = _end(stack, t0)
    assert end["stop_reason"] == "metareasoner" and end["decision_step"] == FIXED_TIME_2S[W], end
    info = _episode_info(stack, end["episode_id"])
    assert info["policy"] == "fixed_time"
    assert f"the 2 s models ({os.path.join(models, 'budgets', '2s')})" in info["policy_note"]
    # an episode of another budget: the model_dir's own set
    assert stack.set_parameters("planner_node", {"running_time": RUNNING_TIME}) == \
        [(True, "")]
    path, _, t1 = _plan(stack, start, goal)
    end = _end(stack, t1)
    assert end["decision_step"] == FIXED_TIME[W], end
    assert "2 s models" not in _episode_info(stack, end["episode_id"])["policy_note"]


# ----------------------------- shutdown
def test_nodes_shut_down_cleanly_on_sigterm(make_stack, sample):
    """SIGTERM (what `ros2 launch` and systemd send): mid-episode, the planner stops the plan,
    still answers it, closes its worker and exits 0; the meta-reasoner exits 0 too."""
    ws, start, goal = sample
    # an episode that ran to its end before the SIGTERM arrived proves nothing: again, on a
    # stack of its own, with four times the running time
    for running_time in (4 * t for t in LONG_EPISODES):
        stack = make_stack(planner_params={"running_time": running_time},
                           mr_params={"policy": "none"})
        workers = children(stack.planner.pid)
        assert len(workers) == 1
        t0 = time.monotonic()
        fut = stack.mon.call_async(stack.mon.request(start, goal))
        eid = _request_event(stack, t0)
        assert stack.mon.wait_for(lambda: len(stack.mon.samples(eid)) >= 2, WAIT)
        assert harness.stop_node(stack.planner, signal.SIGTERM, timeout=60.0) == 0
        assert harness.stop_node(stack.mr, signal.SIGTERM, timeout=60.0) == 0
        assert stack.mon.wait_for(fut.done, WAIT)  # the stopped plan was still answered
        assert fut.result().plan.poses
        end = _end(stack, t0, eid)
        if end["stop_reason"] != "running_time":  # the SIGTERM came mid-episode
            break
    else:
        pytest.fail(f"every episode ended before the SIGTERM ({running_time} s at most)")
    assert end["stop_reason"] == "shutdown" and end["stop_step"] < STEPS
    assert not os.path.exists(f"/proc/{workers[0]}"), "the planning worker outlived its node"
    for proc in (stack.planner, stack.mr):
        out = stack.log(proc)
        assert "Traceback" not in out and "exception" not in out.lower(), out[-3000:]
        assert "shutting down" in out or proc is stack.mr


# ----------------------------- the main job's command
def test_metareason_demo_command(tmp_path):
    """`metareason demo`: both nodes as processes on a domain of its own, one plan, a summary
    and a picture; the nodes end with exit code 0. Its 2 s episode is decided by the model
    set for 2 s, and the summary says so."""
    import json
    import subprocess
    import sys

    models = write_models(str(tmp_path / "models"))
    write_models(models, FIXED_TIME_2S, os.path.join("budgets", "2s"))
    png = tmp_path / "demo.png"
    domain = new_domain()
    proc = subprocess.run(
        [sys.executable, "-m", "metareason_ros.cli.main", "demo", "--running-time", "2.0",
         "--steps", str(STEPS), "--w", str(W), "--model-dir", models,
         "--json", "--out", str(png), "--domain-id", str(domain), "--log-dir",
         str(tmp_path / "logs"), "--timeout", str(STARTUP)],
        capture_output=True, text=True, timeout=600, cwd=ROOT, env=harness.ros_env(domain))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["status"] == "solved" and out["node_exit_codes"] == [0, 0]
    assert out["policy"] == "fixed_time" and out["stop_reason"] == "metareasoner"
    assert out["decision_step"] == FIXED_TIME_2S[W] <= out["stop_step"] < STEPS
    assert "the 2 s models" in out["policy_note"], out["policy_note"]
    assert out["profile_steps"] == list(range(out["stop_step"] + 1))
    assert out["path_length_m"] > math.hypot(out["goal"][0] - out["start"][0],
                                             out["goal"][1] - out["start"][1])
    assert out["final_cost"] <= out["first_cost"]
    assert out["predicted_optimum"] > 0 and 0.0 <= out["q"] <= 1.0 and 0.0 < out["t"] < 1.0
    assert out["utility"] == pytest.approx(W * out["q"] - (1 - W) * out["t"])
    assert png.stat().st_size > 10_000
