"""The nodes in a Nav2 stack: ComputePathToPose with Nav2's error codes, cancel, preemption,
lifecycle transitions, controller-ready paths, a volatile map publisher and Nav2's footprint
string, on real processes over DDS (localhost, a ROS domain of their own).

The map is a Nav2-sized one (0.05 m cells, 12 x 8 m) with a serpentine route, a closed box and a
robot of 0.5 x 0.4 m given as Nav2's footprint string. Planning runs on the work clock with a
seed, so which goals time out does not depend on the machine's load.
"""
import math
import os
import signal
import time

import numpy as np
import pytest

from metareason_ros.core.planning.paths import max_gap
from metareason_ros.core.world.collision import exact_collides
from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import interfaces
from metareason_ros.testing import harness
from metareason_ros.nodes import protocol as proto

pytestmark = pytest.mark.skipif(interfaces.compute_path_to_pose()[0] is None,
                                reason="no ComputePathToPose type (metareason_msgs not built: "
                                "no C++ compiler at set-up)")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config", "metareason.yaml")
RES = 0.05
FOOTPRINT = "[[0.25, 0.2], [0.25, -0.2], [-0.25, -0.2], [-0.25, 0.2]]"
START = (1.0, 1.0, 0.0)
GOAL = (10.5, 2.5, math.pi / 2)
IN_BOX = (10.5, 6.5, 0.0)  # free, but walled in: no path can exist
IN_WALL = (4.0, 3.0, 0.0)
NODE_PARAMS = {"footprint": FOOTPRINT, "map_subscribe_transient_local": False,
               "map_image.resolution": RES}
PLANNER = {**NODE_PARAMS, "clock": "work", "seed": 7, "running_time": 0.3, "steps": 30,
           "phase1_time": 3.0, "map_wait_time": 60.0}
WAIT = 120.0
STARTUP = 120.0


def nav2_map() -> Workspace:
    """12 x 8 m: wall A at x = 4 m open only at the top, wall B at x = 8 m open only at the
    bottom (a serpentine), and a closed 2 x 2 m box around (10.5, 6.5)."""
    w, h = int(12 / RES), int(8 / RES)
    occ = np.zeros((h, w), dtype=bool)

    def block(x0, x1, y0, y1):
        occ[int(round(y0 / RES)):int(round(y1 / RES)), int(round(x0 / RES)):int(round(x1 / RES))] \
            = True

    block(3.9, 4.1, 0.0, 6.5)
    block(7.9, 8.1, 1.5, 8.0)
    block(9.5, 11.5, 5.5, 5.6)
    block(9.5, 11.5, 7.4, 7.5)
    block(9.5, 9.6, 5.5, 7.5)
    block(11.4, 11.5, 5.5, 7.5)
    return Workspace(occ, RES, 0.0, 0.0)


_TAKEN = set()


SPARE_DOMAINS = (1, 29)  # used by no other test file: where a range runs out


def new_domain(lo: int = 91, hi: int = 96) -> int:
    """A domain of the Nav2 test files' own (91..96 and 97..101; test_nodes uses 30..90; once a
    range is used up, 1..29), never one another stack of this run has had: two live stacks on
    one domain would answer each other's requests."""
    for a, b in ((lo, hi), SPARE_DOMAINS):
        free = [d for d in range(a, b + 1)
                if d not in _TAKEN and str(d) != os.environ.get("ROS_DOMAIN_ID")]
        if free:
            d = free[harness.pick_domain_id(0, len(free) - 1)]
            _TAKEN.add(d)
            return d
    raise RuntimeError(f"no unused ROS domain id left in {lo}..{hi} or {SPARE_DOMAINS}")


class Nav2Stack:
    def __init__(self, tmp, *, autostart=True, planner_params=None, domains=(91, 96)):
        self.tmp = tmp
        self.domain = new_domain(*domains)
        extra = {} if autostart else {"autostart_node": False}
        self.planner = self.start("planner_node", {**PLANNER, **extra, **(planner_params or {})})
        self.mr = self.start("metareasoner_node", {**NODE_PARAMS, **extra, "policy": "fraction",
                                                   "normaliser": "geodesic"})
        env = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
        try:
            self.mon = harness.Monitor(self.domain, "nav2_client")
        finally:
            for k, v in env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        self.ws = nav2_map()
        # a costmap-like publisher: volatile, so it publishes again until the nodes have it
        self.volatile = self.mon.node.create_publisher(
            type(conv.workspace_to_occupancy_grid(self.ws)), proto.TOPIC_MAP,
            proto.MAP_QOS_VOLATILE)

    def start(self, kind, params):
        return harness.start_node(kind, self.domain, params, params_file=CONFIG,
                                  log_path=os.path.join(self.tmp, f"{kind}.log"))

    def logs(self):
        return "\n".join(f"--- {kind}\n{harness.read_log(p)[-3000:]}"
                         for kind, p in (("planner", self.planner), ("mr", self.mr)))

    def publish_map_until_ready(self, node="planner_node"):
        """Publish the map (volatile) until the planner has built it and the meta-reasoner has
        it too (a volatile message reaches only the subscriptions matched when it is sent)."""
        t0 = time.monotonic()
        msg = conv.workspace_to_occupancy_grid(self.ws)
        deadline = t0 + STARTUP

        def both():
            return any(st.message.startswith("ready:")
                       for _, st in self.mon.statuses(f"{node}: map", t0)) and \
                any(st.message.startswith("received")
                    for _, st in self.mon.statuses("metareasoner_node: map", t0))

        while time.monotonic() < deadline:
            msg.header.stamp = self.mon.node.get_clock().now().to_msg()
            self.volatile.publish(msg)
            if self.mon.wait_for(both, 1.0):
                return
        raise AssertionError("the nodes never took the volatile map\n" + self.logs())

    def close(self):
        codes = [harness.stop_node(p, signal.SIGINT) for p in (self.planner, self.mr)]
        self.mon.close()
        return codes


@pytest.fixture(scope="module")
def nav2(tmp_path_factory):
    s = Nav2Stack(str(tmp_path_factory.mktemp("nav2")))
    try:
        assert s.mon.action_client().wait_for_server(timeout_sec=STARTUP), s.logs()
        s.publish_map_until_ready()
        yield s
    finally:
        codes = s.close()
        assert codes == [0, 0], s.logs()  # both nodes exit 0 on SIGINT


def _result(stack, start, goal, **kw):
    result, status = stack.mon.compute_path(start, goal, timeout=WAIT, **kw)
    assert result is not None, "the goal was not accepted or not answered\n" + stack.logs()
    return result, status


def test_action_plans_a_dense_verified_path_ending_at_the_goal(nav2):
    from action_msgs.msg import GoalStatus

    feedback = []
    result, status = _result(nav2, START, GOAL, feedback=feedback)
    assert status == GoalStatus.STATUS_SUCCEEDED, (result.error_code, result.error_msg)
    assert result.error_code == 0 and result.error_msg == ""
    poses = conv.path_from_msg(result.path)
    assert result.path.header.frame_id == "map" and len(poses) > 10
    assert max_gap(poses) <= 2 * RES + 1e-9  # a controller's resolution
    assert np.allclose(poses[0], START, atol=1e-9)
    assert np.allclose(poses[-1, :2], GOAL[:2], atol=1e-9)
    assert abs(math.remainder(poses[-1, 2] - GOAL[2], 2 * math.pi)) < 1e-6
    robot = Robot.from_nav2(FOOTPRINT)
    assert not any(exact_collides(nav2.ws, robot, *p) for p in poses)
    seconds = result.planning_time.sec + result.planning_time.nanosec * 1e-9
    assert seconds > 0
    steps = [f.step for f in feedback]
    assert steps and steps == sorted(steps) and all(f.steps == 30 for f in feedback)
    assert all(math.isfinite(f.best_cost) for f in feedback)
    # every computed plan is published, on our topic
    assert nav2.mon.wait_for(lambda: any(len(m.poses) == len(poses) for _, m in nav2.mon.plans),
                             30.0)


def test_nav2_names_are_left_to_nav2(nav2):
    from rclpy.action import get_action_names_and_types

    node = nav2.mon.node
    assert node.count_publishers("/plan") == 0
    assert node.count_subscribers("/goal_pose") == 0
    assert node.count_publishers("/" + proto.TOPIC_PLAN) == 1
    names = dict(get_action_names_and_types(node))
    assert "/" + proto.ACTION_COMPUTE_PATH in names
    assert "/compute_path_to_pose" not in names


@pytest.mark.parametrize("start, goal, code, text", [
    ((-1.0, 1.0, 0.0), GOAL, 203, "START_OUTSIDE_MAP"),
    (START, (13.0, 2.5, 0.0), 204, "GOAL_OUTSIDE_MAP"),
    ((8.0, 4.0, 0.0), GOAL, 205, "START_OCCUPIED"),
    (START, IN_WALL, 206, "GOAL_OCCUPIED"),
    (START, IN_BOX, 208, "NO_VALID_PATH: no path exists"),
])
def test_bad_goals_get_nav2_error_codes(nav2, start, goal, code, text):
    from action_msgs.msg import GoalStatus

    result, status = _result(nav2, start, goal)
    assert status == GoalStatus.STATUS_ABORTED
    assert result.error_code == code and result.error_msg.startswith(text), result.error_msg
    assert not result.path.poses


def test_unknown_planner_and_wrong_frame_and_no_start(nav2):
    result, _ = _result(nav2, START, GOAL, planner_id="RRTfoo")
    assert result.error_code == 201 and "planner_id: 'RRTfoo'" in result.error_msg
    result, _ = _result(nav2, START, GOAL, frame_id="odom")
    assert result.error_code == 202 and "frame 'odom'" in result.error_msg
    result, _ = _result(nav2, START, GOAL, use_start=False)  # no initialpose, no start param
    assert result.error_code == 202 and "use_start is false" in result.error_msg
    result, _ = _result(nav2, START, GOAL, planner_id="PRMstar")  # another planner: served
    assert result.error_code == 0, result.error_msg


def test_phase1_time_exhausted_is_timeout(nav2):
    assert nav2.mon.set_parameters("planner_node", {"phase1_time": 0.01}) == [(True, "")]
    try:
        result, _ = _result(nav2, START, GOAL)
    finally:
        assert nav2.mon.set_parameters("planner_node", {"phase1_time": 3.0}) == [(True, "")]
    assert result.error_code == 207 and result.error_msg.startswith("TIMEOUT"), result.error_msg


def _wait_feedback(feedback, timeout=WAIT):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not feedback:
        time.sleep(0.01)
    assert feedback, "no feedback: phase 2 never started"


def test_cancel_stops_the_plan_and_a_new_goal_preempts(nav2):
    from action_msgs.msg import GoalStatus

    mon = nav2.mon
    assert mon.set_parameters("planner_node", {"running_time": 600.0}) == [(True, "")]
    try:
        feedback = []
        handle = mon.send_goal(START, GOAL, feedback=feedback, timeout=WAIT)
        assert handle is not None and handle.accepted
        _wait_feedback(feedback)
        assert mon.cancel_goal(handle, WAIT) is not None
        result, status = mon.goal_result(handle, WAIT)  # long before 600 s of work
        assert status == GoalStatus.STATUS_CANCELED
        assert result.path.poses  # stopped in phase 2: the best path so far

        first_fb, second_fb = [], []
        first = mon.send_goal(START, GOAL, feedback=first_fb, timeout=WAIT)
        _wait_feedback(first_fb)
        assert mon.set_parameters("planner_node", {"running_time": 0.3}) == [(True, "")]
        second = mon.send_goal(START, GOAL, feedback=second_fb, timeout=WAIT)
        assert second is not None and second.accepted
        r1, s1 = mon.goal_result(first, WAIT)
        r2, s2 = mon.goal_result(second, WAIT)
    finally:
        assert mon.set_parameters("planner_node", {"running_time": 0.3}) == [(True, "")]
    assert s1 == GoalStatus.STATUS_ABORTED and "preempted" in r1.error_msg
    assert s2 == GoalStatus.STATUS_SUCCEEDED and r2.error_code == 0 and r2.path.poses


def test_lifecycle_transitions_on_real_processes(tmp_path):
    """autostart false: unconfigured until configure (the worker and map input start; a map
    is built while inactive), goals rejected until activate, deactivate stops serving,
    cleanup and shutdown release everything; SIGINT then exits 0."""
    s = Nav2Stack(str(tmp_path), autostart=False)
    codes = None
    try:
        mon = s.mon
        for node in ("planner_node", "metareasoner_node"):
            assert mon.lifecycle(node) == "unconfigured", s.logs()
        for node in ("planner_node", "metareasoner_node"):
            assert mon.lifecycle(node, "configure") is True, s.logs()
            assert mon.lifecycle(node) == "inactive"
        assert mon.action_client().wait_for_server(timeout_sec=STARTUP), s.logs()
        s.publish_map_until_ready()  # built while inactive
        handle = mon.send_goal(START, GOAL, timeout=WAIT)
        assert handle is not None and not handle.accepted  # rejected: not active
        for node in ("metareasoner_node", "planner_node"):
            assert mon.lifecycle(node, "activate") is True, s.logs()
            assert mon.lifecycle(node) == "active"
        result, _ = _result(s, START, GOAL)
        assert result.error_code == 0, result.error_msg
        assert mon.lifecycle("planner_node", "deactivate") is True
        assert mon.lifecycle("planner_node") == "inactive"
        handle = mon.send_goal(START, GOAL, timeout=WAIT)
        assert handle is not None and not handle.accepted
        assert mon.lifecycle("planner_node", "cleanup") is True
        assert mon.lifecycle("planner_node") == "unconfigured"
        assert mon.wait_for(lambda: not mon.action_client().server_is_ready(), WAIT)
        assert mon.lifecycle("planner_node", "configure") is True  # and back again
        assert mon.lifecycle("planner_node", "activate") is True
        s.publish_map_until_ready()
        result, _ = _result(s, START, GOAL)
        assert result.error_code == 0, result.error_msg
        assert mon.lifecycle("metareasoner_node", "shutdown") is True
        assert mon.lifecycle("metareasoner_node") == "finalized"
    finally:
        codes = s.close()
    assert codes == [0, 0], s.logs()
