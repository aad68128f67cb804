"""The node stacks of the test_nodes_*.py files (end to end over DDS: planner_node and
metareasoner_node as real processes, a monitor node in the test process) and the helpers their
tests share. Localhost discovery; every stack of nodes has a ROS domain id of its own.

Each test sets up the node state it needs, in any order, with the fixtures of conftest.py:
- ``stack``: a planner and a meta-reasoner shared by the tests of a module that leave them as
  they found them (the fixture restarts a node that died, puts the good map back if it is not
  the one held, waits until no episode is in flight and resets every parameter a test may
  change, in setup and teardown, whether or not the test passed);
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

from metareason_ros.core.world.workspace import Workspace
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


def _line(goal, start):
    return math.hypot(goal[0] - start[0], goal[1] - start[1])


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
