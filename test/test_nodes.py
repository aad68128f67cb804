"""End to end over DDS: planner_node and metareasoner_node as real processes, a monitor node in
this process. Localhost discovery and a domain id of this module's own (random in 30..90).

The tests share one planner and one meta-reasoner (module fixture) and run in file order: some
kill and restart the meta-reasoner, the last ones signal the nodes.
"""
import math
import os
import signal
import time

import numpy as np
import pytest
import yaml

from metareason_ros.core.workspace import Workspace
from metareason_ros.data import SAMPLE_MAP
from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import harness
from metareason_ros.nodes import protocol as proto

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config", "metareason.yaml")
RUNNING_TIME = 1.0
STEPS = 50
# The meta-reasoner runs a real model file (fixed time, as `metareason train` writes it) found
# by policy "auto" in a model directory of the test's own: stop step per w.
FIXED_TIME = {0.2: 45, 0.5: 30, 0.8: 20}
W = 0.8
MAP_PARAMS = {"map_image.resolution": 1.0}  # both nodes read images of the 1 m test maps
PLANNER_PARAMS = {"running_time": RUNNING_TIME, "steps": STEPS, "phase1_time": 5.0,
                  "map_wait_time": 60.0, **MAP_PARAMS}
CALL_TIMEOUT = 60.0
STARTUP = 90.0  # generous: the machine is shared


@pytest.fixture(scope="module")
def domain_id():
    return harness.pick_domain_id(30, 90)


@pytest.fixture(scope="module")
def sample():
    ws = Workspace.from_yaml(SAMPLE_MAP)
    with open(SAMPLE_MAP, encoding="utf-8") as f:
        meta = yaml.safe_load(f)
    return ws, tuple(meta["start"]), tuple(meta["goal"])


def write_models(model_dir):
    from metareason_ros.core.policies.registry import save_policy
    from metareason_ros.core.policies.simple import FixedTimePolicy

    ws = sorted(FIXED_TIME)
    save_policy(FixedTimePolicy(ws, [FIXED_TIME[w] for w in ws]),
                os.path.join(model_dir, "policies", "RRTstar", "fixed_time.npz"),
                {"method": "fixed_time", "planner": "RRTstar", "w": ws})
    return model_dir


class Stack:
    def __init__(self, domain, tmp, ws):
        self.domain, self.tmp, self.ws = domain, tmp, ws
        self.mr_params = {"policy": "auto", "w": W, **MAP_PARAMS,
                          "model_dir": write_models(os.path.join(tmp, "models"))}
        self.planner = self.start("planner_node", PLANNER_PARAMS)
        self.mr = self.start("metareasoner_node", self.mr_params)
        self.mon = harness.Monitor(domain, "test_monitor")

    def start(self, kind, params, name=None):
        return harness.start_node(kind, self.domain, params, params_file=CONFIG,
                                  log_path=os.path.join(self.tmp, f"{name or kind}.log"))

    def log(self, proc):
        return harness.read_log(proc)


@pytest.fixture(scope="module")
def stack(domain_id, sample, tmp_path_factory):
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    tmp = str(tmp_path_factory.mktemp("nodes"))
    ws = sample[0]
    s = Stack(domain_id, tmp, ws)
    try:
        s.mon.publish_map(ws)
        assert s.mon.wait_service(STARTUP), s.log(s.planner)[-3000:]
        assert s.mon.wait_status("planner_node: map", "ready", STARTUP), s.log(s.planner)[-3000:]
        assert s.mon.wait_status("metareasoner_node: map", "received", STARTUP), \
            s.log(s.mr)[-3000:]
        yield s
    finally:
        for p in (s.planner, s.mr):
            harness.stop_node(p, signal.SIGINT)
        s.mon.close()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _plan(stack, start, goal, **kw):
    t0 = time.monotonic()
    path, seconds = stack.mon.call(stack.mon.request(start, goal, **kw), timeout=CALL_TIMEOUT)
    assert path is not None, "make_plan did not answer"
    return path, seconds, t0


def _end(stack, since):
    end = stack.mon.wait_for(lambda: stack.mon.last_episode_end(since), 10.0)
    assert end is not None, "no episode end"
    return end


def _failure(stack, since, code):
    """The make_plan diagnostics status with this code after ``since`` (waits for it)."""
    def find():
        for _, st in stack.mon.statuses("planner_node: make_plan", since):
            kv = {v.key: v.value for v in st.values}
            if kv.get("code") == code:
                return st
        return None
    st = stack.mon.wait_for(find, 10.0)
    assert st is not None, (code, [(s.message) for _, s in stack.mon.statuses("make_plan",
                                                                              since)])
    return st


def _occupied_point(ws):
    col = int(np.argmax(ws.occupied.sum(axis=0)))  # inside the wall
    row = int(np.argmax(ws.occupied[:, col]))
    while not ws.occupied[row + 5, col]:
        row += 1
    x, y = ws.cell_to_world(col, row + 5)
    return float(x), float(y)


# ----------------------------- the demo path, and parameters
def test_plan_profile_and_metareasoner_stop(stack, sample):
    ws, start, goal = sample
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
                                          else None)(stack.mon.samples(eid)), 5.0)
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
    decisions = stack.mon.wait_for(lambda: stack.mon.decisions_for(eid), 5.0)
    first_stop = next(d for d in decisions if d.stop)
    assert first_stop.step == FIXED_TIME[W]
    assert all(not d.stop for d in decisions if d.step < first_stop.step)
    assert end["stop_reason"] == "metareasoner" and end["decision_step"] == first_stop.step
    assert first_stop.step <= end["stop_step"] < STEPS
    assert end["phase2_time_s"] < RUNNING_TIME
    assert end["planning_time_s"] < end["first_solution_s"] + RUNNING_TIME
    # the policy came from the model file, found by "auto"
    config = [s for _, s in stack.mon.statuses("metareasoner_node: config")]
    assert config and config[-1].message.startswith("policy fixed_time")
    # the normaliser used the map (grid geodesic > straight line) and q is in [0, 1]
    line = math.hypot(goal[0] - start[0], goal[1] - start[1])
    assert first_stop.predicted_optimum > line
    assert all(0.0 <= d.q <= 1.0 for d in decisions)


def test_rviz_goal_pose_plans_from_the_initial_pose_onto_plan(stack, sample):
    from geometry_msgs.msg import PoseWithCovarianceStamped

    ws, start, goal = sample
    mon = stack.mon
    assert mon.wait_for(lambda: mon.goal_pub.get_subscription_count() >= 1
                        and mon.initial_pose_pub.get_subscription_count() >= 1, 30.0)
    initial = PoseWithCovarianceStamped()
    initial.header.frame_id = "map"
    initial.pose.pose = conv.xyyaw_to_pose(*start)
    mon.initial_pose_pub.publish(initial)
    time.sleep(0.5)  # "2D Pose Estimate" comes first, then "2D Goal Pose"
    t0 = time.monotonic()
    mon.goal_pub.publish(conv.pose_stamped(*goal, frame_id="map"))
    plans = mon.wait_for(lambda: [p for t, p in mon.plans if t >= t0 and p.poses], CALL_TIMEOUT)
    assert plans, [m.message for _, m in mon.statuses("goal_pose", t0)]
    poses = conv.path_from_msg(plans[-1])
    assert poses[0] == pytest.approx(start, abs=1e-6) and plans[-1].header.frame_id == "map"
    end = _end(stack, t0)
    assert end["source"] == "goal_pose" and end["stop_reason"] == "metareasoner"


def test_parameter_change_takes_effect_at_the_next_episode(stack, sample):
    ws, start, goal = sample
    t0 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    req = stack.mon.wait_for(lambda: [e for t, e in stack.mon.episodes
                                      if t >= t0 and e["event"] == "request"], 30.0)
    eid = req[0]["episode_id"]
    assert stack.mon.wait_for(lambda: len(stack.mon.decisions_for(eid)) >= 1, 30.0)
    assert stack.mon.set_parameters("metareasoner_node", {"w": 0.5}) == [(True, "")]
    bad = stack.mon.set_parameters("metareasoner_node", {"w": 1.5})
    assert bad and not bad[0][0]
    assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
    assert _end(stack, t0)["decision_step"] == FIXED_TIME[W]  # this episode: as it began
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    assert _end(stack, t1)["decision_step"] == FIXED_TIME[0.5]  # the next one


# ----------------------------- faults
def _children(pid):
    """Process ids whose parent is ``pid`` (from /proc: no procps needed)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", encoding="utf-8") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry))
    return out


def test_a_crashed_planning_worker_fails_one_request_and_is_replaced(stack, sample):
    ws, start, goal = sample
    workers = _children(stack.planner.pid)
    assert len(workers) == 1, workers  # planning runs in a process of its own
    t0 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    req = stack.mon.wait_for(lambda: [e for t, e in stack.mon.episodes
                                      if t >= t0 and e["event"] == "request"], 30.0)
    assert stack.mon.wait_for(lambda: len(stack.mon.samples(req[0]["episode_id"])) >= 2, 30.0)
    os.kill(workers[0], signal.SIGKILL)  # as if OMPL had crashed mid-plan
    assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
    assert not fut.result().plan.poses
    st = _failure(stack, t0, "PLANNER_CRASHED")
    assert "exit code -9" in st.message
    # the node lives on: the next request starts a new worker, rebuilds the map, plans
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    assert _end(stack, t1)["status"] == "solved"
    assert stack.planner.poll() is None
    new = _children(stack.planner.pid)
    assert len(new) == 1 and new != workers


# The killed meta-reasoner's DDS participant lingers until its lease expires (~20 s), so the
# tests that do not need a meta-reasoner run next, and the one that needs none at all after them.
def test_metareasoner_killed_mid_episode(stack, sample):
    ws, start, goal = sample
    res = stack.mon.set_parameters("metareasoner_node", {"w": 0.2})  # stop at step 45
    assert res == [(True, "")]
    t0 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    req = stack.mon.wait_for(lambda: [e for t, e in stack.mon.episodes
                                      if t >= t0 and e["event"] == "request"], 30.0)
    eid = req[0]["episode_id"]
    assert stack.mon.wait_for(lambda: len(stack.mon.decisions_for(eid)) >= 3, 30.0)
    stack.mr.kill()
    stack.mr.wait(10)
    assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
    assert fut.result().plan.poses
    end = _end(stack, t0)
    assert end["episode_id"] == eid and end["stop_reason"] == "running_time"
    assert end["stop_step"] == STEPS
    assert end["phase2_time_s"] < RUNNING_TIME + 0.5  # returned by the running time


def test_bad_requests_get_an_empty_path_and_the_reason(stack, sample):
    ws, start, goal = sample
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
    for code, s, g, kw in cases:
        path, seconds, t0 = _plan(stack, s, g, **kw)
        assert not path.poses, code
        assert path.header.frame_id == "map"
        st = _failure(stack, t0, code)
        assert code in st.message and st.level == st.ERROR
        assert seconds < 5.0, (code, seconds)
    log = stack.log(stack.planner)
    assert "START_OCCUPIED" in log and "WRONG_FRAME" in log
    path, _, _ = _plan(stack, start, goal)
    assert path.poses


def test_bad_maps_are_rejected_with_the_field_and_a_good_one_restores(stack, sample):
    ws, start, goal = sample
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
        st = stack.mon.wait_status("planner_node: map", "INVALID_MAP", 30.0, since=t0)
        assert st is not None and code_text in st.message
        path, _, t1 = _plan(stack, start, goal)
        assert not path.poses
        assert code_text in _failure(stack, t1, "INVALID_MAP").message
    # the same map as an occupancy image (map_image path), then again as the grid
    t0 = time.monotonic()
    stack.mon.image_pub.publish(conv.workspace_to_image(ws))
    assert stack.mon.wait_status("planner_node: map", "from map_image", 60.0, since=t0)
    path, _, _ = _plan(stack, start, goal)
    assert path.poses
    t0 = time.monotonic()
    stack.mon.publish_raw_map(good)
    assert stack.mon.wait_status("planner_node: map", "ready", 60.0, since=t0)


def test_two_concurrent_requests_one_is_busy(stack, sample):
    ws, start, goal = sample
    t0 = time.monotonic()
    futs = [stack.mon.call_async(stack.mon.request(start, goal)) for _ in range(2)]
    assert stack.mon.wait_for(lambda: all(f.done() for f in futs), CALL_TIMEOUT)
    paths = [f.result().plan for f in futs]
    assert sorted(bool(p.poses) for p in paths) == [False, True]
    st = _failure(stack, t0, "BUSY")
    assert "one plan at a time" in st.message
    path, _, _ = _plan(stack, start, goal)  # and the node is free again
    assert path.poses


def test_invalid_planner_parameters_are_rejected(stack, tmp_path):
    bad = stack.mon.set_parameters("planner_node", {"planner": "RRTfoo"})
    assert bad and not bad[0][0] and "RRTfoo" in bad[0][1]
    bad = stack.mon.set_parameters("planner_node", {"planner_params": "rangee=3"})
    assert bad and not bad[0][0] and "rangee" in bad[0][1]
    bad = stack.mon.set_parameters("planner_node", {"running_time": -1.0})
    assert bad and not bad[0][0]
    bad = stack.mon.set_parameters("planner_node", {"frame_id": "odom"})
    assert bad and not bad[0][0]  # read-only
    ok = stack.mon.set_parameters("planner_node", {"running_time": RUNNING_TIME})
    assert ok == [(True, "")]
    # at start-up: exit 2 with the reason, no traceback
    for params, text in (({"running_time": -1.0}, "running_time"),
                         ({"planner": "RRTfoo"}, "RRTfoo")):
        proc = harness.start_node("planner_node", stack.domain, params,
                                  log_path=str(tmp_path / f"bad_{text}.log"))
        assert proc.wait(60) == 2
        out = harness.read_log(proc)
        assert text in out and "Traceback" not in out


def test_metareasoner_fails_fast_on_a_bad_model_file(stack, tmp_path):
    good = write_models(str(tmp_path / "good"))
    with open(os.path.join(good, "policies", "RRTstar", "fixed_time.npz"), "rb") as f:
        data = f.read()
    corrupt = tmp_path / "policies" / "RRTstar" / "dos.npz"
    corrupt.parent.mkdir(parents=True)
    corrupt.write_bytes(data[:len(data) // 2])  # a truncated copy of a good file
    missing = str(tmp_path / "policies" / "RRTstar" / "rnn.npz")
    cases = [({"policy": "rnn", "model_dir": str(tmp_path)}, missing, "no such file"),
             ({"policy": "auto", "model_dir": str(tmp_path)}, str(corrupt), "corrupt"),
             ({"policy": "fraction", "model_dir": str(tmp_path), "normaliser": "cnn"},
              str(tmp_path / "normaliser" / "cnn"), "no "),
             ({"policy": "fraction", "footprint": [0.0, 0.0, 1.0, 0.0]}, "footprint",
              "at least 3"),
             # the shipped CNN learned the L shape: refused by name for another robot
             ({"policy": "fraction", "normaliser": "cnn",
               "footprint": [-0.25, -0.2, 0.25, -0.2, 0.25, 0.2, -0.25, 0.2]},
              "normaliser 'cnn'", "not of this robot's")]
    procs = [harness.start_node("metareasoner_node", stack.domain, params,
                                log_path=str(tmp_path / f"mr_{i}.log"))
             for i, (params, _, _) in enumerate(cases)]  # in parallel: each imports torch
    # the params file's wildcard section reaches the node (a bad footprint there stops it)
    wildcard = tmp_path / "wildcard.yaml"
    wildcard.write_text("/**:\n  ros__parameters:\n    footprint: [0.0, 0.0, 1.0, 0.0]\n")
    procs.append(harness.start_node("metareasoner_node", stack.domain, {"policy": "fraction"},
                                    params_file=str(wildcard),
                                    log_path=str(tmp_path / "mr_wildcard.log")))
    cases.append(({}, "footprint", "at least 3"))
    for proc, (params, path, text) in zip(procs, cases):
        assert proc.wait(90) == 2
        out = harness.read_log(proc)
        assert path in out and text in out and "Traceback" not in out, out


def test_shipped_params_file_reaches_a_namespaced_node(stack, tmp_path):
    """The params file's node sections are keyed /**/<node>: a node under a namespace (the launch
    file's namespace:=robot1) still gets them (a plain 'metareasoner_node:' key would not match
    /robot1/metareasoner_node and the edited values would silently be the defaults)."""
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
        assert ("metareasoner_node", "/robot1") in \
            stack.mon.node.get_node_names_and_namespaces()
    finally:
        harness.stop_node(proc)


def test_without_metareasoner_and_with_stale_decisions(stack, sample):
    ws, start, goal = sample
    assert stack.mr.poll() is not None  # killed by the previous test
    assert stack.mon.wait_for(lambda: stack.mon.node.count_publishers(proto.TOPIC_STOP) == 0,
                              30.0)
    path, _, t0 = _plan(stack, start, goal)
    assert path.poses
    first = _end(stack, t0)
    assert first["stop_reason"] == "running_time" and first["stop_step"] == STEPS
    log = stack.log(stack.planner)
    assert log.count("no meta-reasoner") == 1
    # decisions that must not stop the current episode: an earlier episode's, a future step's,
    # an unknown episode's, a malformed one, a duplicate of the earlier episode's
    pub = stack.mon.stop_publisher()
    assert stack.mon.wait_for(lambda: pub.get_subscription_count() >= 1, 30.0)
    t1 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    req = stack.mon.wait_for(lambda: [e for t, e in stack.mon.episodes
                                      if t >= t1 and e["event"] == "request"], 30.0)
    eid = req[0]["episode_id"]
    assert eid != first["episode_id"]
    assert stack.mon.wait_for(lambda: len(stack.mon.samples(eid)) >= 3, 30.0)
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
    end = _end(stack, t1)
    assert end["episode_id"] == eid
    assert end["stop_reason"] == "running_time" and end["stop_step"] == STEPS
    log = stack.log(stack.planner)
    assert "ignored a decision for step 50" in log and "malformed decision" in log
    assert log.count("no meta-reasoner") == 1  # warned once
    stack.mon.node.destroy_publisher(pub)
    stack.mon._stop_pub = None


def test_metareasoner_started_after_the_planner_and_map(stack, sample):
    ws, start, goal = sample
    t0 = time.monotonic()
    stack.mr = stack.start("metareasoner_node", stack.mr_params, name="metareasoner_node_late")
    # the map is transient-local: the late meta-reasoner still gets it
    assert stack.mon.wait_status("metareasoner_node: map", "received", STARTUP, since=t0), \
        stack.log(stack.mr)[-3000:]
    mon = stack.mon
    assert mon.wait_for(lambda: mon.node.count_publishers(proto.TOPIC_STOP) >= 1
                        and mon.node.count_subscribers(proto.TOPIC_PROFILE) >= 2, 30.0)
    # The planner discovers the new participant on its own schedule (slower under load): an
    # episode that begins before it has matched the meta-reasoner runs to its running time.
    # The next one is stopped by it.
    ends = []
    for _ in range(3):
        path, _, t1 = _plan(stack, start, goal)
        assert path.poses
        ends.append(_end(stack, t1))
        if ends[-1]["stop_reason"] == "metareasoner":
            break
    end = ends[-1]
    assert end["stop_reason"] == "metareasoner", ends
    assert end["decision_step"] == FIXED_TIME[W]
    decisions = stack.mon.decisions_for(end["episode_id"])
    line = math.hypot(goal[0] - start[0], goal[1] - start[1])
    assert decisions and decisions[0].predicted_optimum > line  # computed on the map


def test_metareasoner_reads_the_planners_map_inputs_and_rejects_the_same_bad_maps(stack, sample):
    """The normaliser's map: bad grids (and a map in another frame) are rejected by both nodes
    naming the same field; an occupancy image on map_image reaches the meta-reasoner too."""
    ws, start, goal = sample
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
            st = mon.wait_status(f"{node}: map", "INVALID_MAP", 30.0, since=t0)
            assert st is not None and code_text in st.message, (node, code_text)
    t0 = time.monotonic()
    mon.image_pub.publish(conv.workspace_to_image(ws))  # read with the map_image.* parameters
    st = mon.wait_status("metareasoner_node: map", "from map_image", 60.0, since=t0)
    assert st is not None and f"received {ws.width}x{ws.height}@1 " in st.message
    assert mon.wait_status("planner_node: map", "from map_image", 60.0, since=t0)
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    decisions = mon.decisions_for(_end(stack, t1)["episode_id"])
    line = math.hypot(goal[0] - start[0], goal[1] - start[1])
    assert decisions and decisions[0].predicted_optimum > line  # the image's map, not none
    t0 = time.monotonic()
    mon.publish_raw_map(conv.workspace_to_occupancy_grid(ws, "map"))
    assert mon.wait_status("metareasoner_node: map", "from map", 60.0, since=t0)
    assert mon.wait_status("planner_node: map", "ready", 60.0, since=t0)


# ----------------------------- shutdown
def test_nodes_shut_down_cleanly_on_signals(stack, sample):
    ws, start, goal = sample
    t0 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    req = stack.mon.wait_for(lambda: [e for t, e in stack.mon.episodes
                                      if t >= t0 and e["event"] == "request"], 30.0)
    eid = req[0]["episode_id"]
    assert stack.mon.wait_for(lambda: len(stack.mon.samples(eid)) >= 2, 30.0)
    assert harness.stop_node(stack.planner, signal.SIGTERM) == 0  # mid-episode
    assert harness.stop_node(stack.mr, signal.SIGINT) == 0
    assert stack.mon.wait_for(fut.done, 10.0)  # the stopped plan was still answered
    for proc in (stack.planner, stack.mr):
        out = stack.log(proc)
        assert "Traceback" not in out and "exception" not in out.lower(), out[-3000:]


# ----------------------------- the main job's command
def test_metareason_demo_command(tmp_path):
    """`metareason demo`: both nodes as processes on a domain of its own, one plan, a summary
    and a picture; the nodes end with exit code 0."""
    import json
    import subprocess
    import sys

    models = write_models(str(tmp_path / "models"))
    png = tmp_path / "demo.png"
    domain = harness.pick_domain_id(30, 90)
    proc = subprocess.run(
        [sys.executable, "-m", "metareason_ros.cli.main", "demo", "--running-time",
         str(RUNNING_TIME), "--steps", str(STEPS), "--w", str(W), "--model-dir", models,
         "--json", "--out", str(png), "--domain-id", str(domain), "--log-dir",
         str(tmp_path / "logs")],
        capture_output=True, text=True, timeout=240, cwd=ROOT, env=harness.ros_env(domain))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["status"] == "solved" and out["node_exit_codes"] == [0, 0]
    assert out["policy"] == "fixed_time" and out["stop_reason"] == "metareasoner"
    assert out["decision_step"] == FIXED_TIME[W] <= out["stop_step"] < STEPS
    assert out["profile_steps"] == list(range(out["stop_step"] + 1))
    assert out["path_length_m"] > math.hypot(out["goal"][0] - out["start"][0],
                                             out["goal"][1] - out["start"][1])
    assert out["final_cost"] <= out["first_cost"]
    assert out["predicted_optimum"] > 0 and 0.0 <= out["q"] <= 1.0 and 0.0 < out["t"] < 1.0
    assert out["utility"] == pytest.approx(W * out["q"] - (1 - W) * out["t"])
    assert png.stat().st_size > 10_000
