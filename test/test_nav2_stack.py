"""planner_node inside a Nav2-like stack, on real processes over DDS: the robot's pose from TF
(``/tf_static`` map -> odom, ``/tf`` odom -> base_link at 10 Hz, each transform stamped 0.15-0.3 s
before it is sent, as late odometry) for ``use_start: false``, a goal
in ``odom``, Nav2's planner ids, ComputePathThroughPoses, IsPathValid on a map that changes,
and the warning for a footprint that cannot fit the map.

The map and the robot are test_nav2's (12 x 8 m at 0.05 m, a 0.5 x 0.4 m box given as Nav2's
footprint string); planning runs on the work clock with a seed.
"""
import math
import time

import numpy as np
import pytest

from metareason_ros.core.world.collision import exact_collides
from metareason_ros.core.world.robot import L_SHAPE, Robot
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import interfaces
from metareason_ros.testing import harness
from metareason_ros.testing.tf_broadcast import TfBroadcaster
from metareason_ros.nodes.tf_lookup import compose, invert, tf_backend

from test_nav2 import FOOTPRINT, GOAL, IN_WALL, START, STARTUP, Nav2Stack, _result

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(interfaces.compute_path_through_poses()[0] is None
                       or interfaces.is_path_valid()[0] is None or tf_backend() is None,
                       reason="metareason_msgs or tf2_msgs not built (scripts/build_msgs.py)"),
]
MAP_ODOM = (0.4, 0.2, 0.05)  # odom in map
ODOM_BASE = (0.6, 0.8, -0.05)  # the robot in odom
VIA = (6.0, 4.0, 0.0)  # between the two walls
IDS = {"planner_plugins": ["GridBased", "Fast"], "Fast.plugin": "PRMstar"}


def _publish_until_ready(stack, ws, timeout=STARTUP):
    """Publish ``ws`` (volatile, as a costmap) until the planner says a map is ready."""
    t0 = time.monotonic()
    msg = conv.workspace_to_occupancy_grid(ws)
    while time.monotonic() < t0 + timeout:
        msg.header.stamp = stack.mon.node.get_clock().now().to_msg()
        stack.volatile.publish(msg)
        if stack.mon.wait_for(lambda: any(st.message.startswith("ready:") for _, st in
                                          stack.mon.statuses("planner_node: map", t0)), 1.0):
            return
    raise AssertionError("the planner never built the map\n" + stack.logs())


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    s = Nav2Stack(str(tmp_path_factory.mktemp("nav2_stack")), planner_params=IDS,
                  domains=(97, 101))
    tf = TfBroadcaster(s.mon.node, 10.0, lag_s=(0.15, 0.3))
    try:
        tf.static("map", "odom", MAP_ODOM)
        tf.moving = ("odom", "base_link", ODOM_BASE)
        s.tf = tf
        assert s.mon.action_client().wait_for_server(timeout_sec=STARTUP), s.logs()
        _publish_until_ready(s, s.ws)
        yield s
    finally:
        tf.close()
        codes = s.close()
        assert codes == [0, 0], s.logs()


def _plan(stack, start, goal, **kw):
    """ComputePathToPose with Nav2's default id (an empty one names neither of two ids)."""
    kw.setdefault("planner_id", "GridBased")
    return _result(stack, start, goal, **kw)


def _through(stack, start, goals, **kw):
    kw.setdefault("planner_id", "GridBased")
    return stack.mon.compute_path_through(start, goals, timeout=120.0, **kw)


def _same_pose(a, b, tol=1e-6) -> bool:
    return (abs(a[0] - b[0]) < tol and abs(a[1] - b[1]) < tol
            and abs(math.remainder(a[2] - b[2], math.tau)) < tol)


def test_use_start_false_starts_at_the_tf_pose_and_a_goal_in_odom_ends_at_its_map_pose(stack):
    robot = compose(MAP_ODOM, ODOM_BASE)  # where TF says the robot is, in map
    goal_in_odom = compose(invert(MAP_ODOM), GOAL)
    result, _ = _plan(stack, (0.0, 0.0, 0.0), goal_in_odom, use_start=False,
                                  frame_id="odom")
    assert result.error_code == 0, result.error_msg
    assert result.path.header.frame_id == "map"
    poses = conv.path_from_msg(result.path)
    assert _same_pose(poses[0], robot), (poses[0], robot)
    assert _same_pose(poses[-1], GOAL), (poses[-1], GOAL)


def test_an_old_transform_is_used_and_an_unknown_frame_is_tf_error(stack):
    """As Nav2: the robot's pose is the latest transform whatever its age (odometry stopped
    a second ago still answers); a frame no transform reaches within transform_tolerance is
    TF_ERROR naming both frames."""
    stack.tf.moving = None  # odometry stops
    try:
        time.sleep(1.0)  # > transform_tolerance (0.3 s)
        result, _ = _plan(stack, START, GOAL, use_start=False)
        assert result.error_code == 0, result.error_msg
        poses = conv.path_from_msg(result.path)
        assert _same_pose(poses[0], compose(MAP_ODOM, ODOM_BASE)), poses[0]
    finally:
        stack.tf.moving = ("odom", "base_link", ODOM_BASE)
    result, _ = _plan(stack, START, GOAL, frame_id="nowhere")
    assert result.error_code == 202 and "'nowhere'" in result.error_msg, result.error_msg
    assert "'map'" in result.error_msg, result.error_msg
    result, _ = _plan(stack, START, GOAL, use_start=False)  # odometry back: served
    assert result.error_code == 0, result.error_msg


@pytest.mark.parametrize("planner_id, code, planner", [
    ("GridBased", 0, "RRTstar"),  # every default Nav2 behavior tree's id: the planner parameter
    ("Fast", 0, "PRMstar"),  # Fast.plugin
    ("", 201, None),  # two ids: an empty one names neither (as Nav2's planner server)
    ("Bogus", 201, None),
])
def test_nav2_planner_ids(stack, planner_id, code, planner):
    t0 = time.monotonic()
    result, _ = _plan(stack, START, GOAL, planner_id=planner_id)
    assert result.error_code == code, result.error_msg
    if planner is None:
        assert result.error_msg.startswith("INVALID_PLANNER: planner_id")
        assert result.error_msg.count("INVALID_PLANNER") == 1, result.error_msg
        return
    mon = stack.mon
    assert mon.wait_for(lambda: mon.last_episode_end(t0) is not None, 30.0)
    assert mon.last_episode_end(t0)["planner"] == planner


def test_through_poses_passes_exactly_through_every_goal(stack):
    feedback = []
    result, _ = _through(stack, START, [VIA, GOAL], feedback=feedback)
    assert result is not None, stack.logs()
    assert result.error_code == 0, result.error_msg
    poses = conv.path_from_msg(result.path)
    assert _same_pose(poses[0], START) and _same_pose(poses[-1], GOAL)
    via = [i for i, p in enumerate(poses) if _same_pose(p, VIA, 1e-9)]
    assert len(via) == 1 and 0 < via[0] < len(poses) - 1, via  # once, inside the path
    assert not any(exact_collides(stack.ws, Robot.from_nav2(FOOTPRINT), *p) for p in poses)
    assert {f.leg for f in feedback} == {0, 1} and all(f.legs == 2 for f in feedback)


def test_through_poses_codes(stack):
    result, _ = _through(stack, START, [])
    assert result.error_code == 309 and result.error_msg.startswith("NO_VIAPOINTS_GIVEN")
    result, _ = _through(stack, START, [VIA, IN_WALL])
    assert result.error_code == 306 and "goal 1" in result.error_msg, result.error_msg
    assert not result.path.poses


def test_is_path_valid_before_and_after_an_obstacle_appears_on_the_path(stack):
    result, _ = _plan(stack, START, GOAL)
    assert result.error_code == 0, result.error_msg
    poses = conv.path_from_msg(result.path)
    assert stack.mon.is_path_valid(poses) == (True, [])
    mid = poses[len(poses) // 2]
    occ = stack.ws.occupied.copy()
    c, r = stack.ws.world_to_cell(mid[0], mid[1])
    occ[max(0, r - 4):r + 5, max(0, c - 4):c + 5] = True  # a 0.45 m box on the path
    blocked = Workspace(occ, stack.ws.resolution, stack.ws.origin_x, stack.ws.origin_y)
    robot = Robot.from_nav2(FOOTPRINT)
    try:
        _publish_until_ready(stack, blocked)
        valid, bad = stack.mon.is_path_valid(poses)
        assert not valid
        expected = [i for i, p in enumerate(poses) if exact_collides(blocked, robot, *p)]
        assert bad == expected and len(poses) // 2 in bad
    finally:
        _publish_until_ready(stack, stack.ws)
    assert stack.mon.is_path_valid(poses) == (True, [])
    outside = np.vstack([poses, [[-5.0, -5.0, 0.0]]])  # off the map: invalid too
    assert stack.mon.is_path_valid(outside) == (False, [len(poses)])


def _with_box(ws, x, y, half=4):
    occ = ws.occupied.copy()
    c, r = ws.world_to_cell(x, y)
    occ[max(0, r - half):r + half + 1, max(0, c - half):c + half + 1] = True
    return Workspace(occ, ws.resolution, ws.origin_x, ws.origin_y)


def test_is_path_valid_checks_from_the_pose_nearest_the_robot_onward(stack):
    """As Jazzy's planner_server: an obstacle on the part of the path already driven does not
    invalidate it; one ahead of the robot does, and only poses from the robot on are named."""
    result, _ = _plan(stack, START, GOAL)
    assert result.error_code == 0, result.error_msg
    poses = conv.path_from_msg(result.path)
    n = len(poses)
    k = n // 2
    stack.tf.moving = ("odom", "base_link", compose(invert(MAP_ODOM), tuple(poses[k])))
    robot = Robot.from_nav2(FOOTPRINT)
    try:
        time.sleep(1.0)  # the robot's new pose reaches the node
        behind = _with_box(stack.ws, *poses[n // 6][:2])
        _publish_until_ready(stack, behind)
        assert any(exact_collides(behind, robot, *p) for p in poses[:k])  # a real obstacle
        assert stack.mon.is_path_valid(poses) == (True, [])
        ahead = _with_box(stack.ws, *poses[5 * n // 6][:2])
        _publish_until_ready(stack, ahead)
        valid, bad = stack.mon.is_path_valid(poses)
        expected = [i for i in range(k, n) if exact_collides(ahead, robot, *poses[i])]
        assert not valid and bad == expected and expected, (bad, expected, k)
    finally:
        stack.tf.moving = ("odom", "base_link", ODOM_BASE)
        _publish_until_ready(stack, stack.ws)
        time.sleep(1.0)


def test_a_footprint_that_cannot_fit_the_map_is_named(tmp_path):
    """The default footprint (the paper's 40 x 28 m L) on an 80 x 60 m building map (0.5 m
    cells, so that the build for so large a footprint stays short): said once, at the map's
    arrival, naming the parameters; a 205 names the footprint it checked."""
    occ = np.zeros((120, 160), dtype=bool)
    occ[:, 80:82] = True  # a wall at x = 40 m
    big = Workspace(occ, 0.5)
    s = Nav2Stack(str(tmp_path), planner_params={
        "footprint": [float(v) for xy in L_SHAPE for v in xy], "map_image.resolution": 0.5},
        domains=(97, 101))
    try:
        assert s.mon.action_client().wait_for_server(timeout_sec=STARTUP), s.logs()
        _publish_until_ready(s, big)
        msg = conv.workspace_to_occupancy_grid(big)
        for _ in range(3):  # the same map again (unchanged: not built, not said again)
            s.volatile.publish(msg)
            time.sleep(0.3)
        result, _ = _plan(s, (20.0, 20.0, 0.0), (60.0, 20.0, 0.0))
        assert result.error_code == 205, result.error_msg
        assert "checked with the footprint [[-6, -6], [34, -6]" in result.error_msg
        log = harness.read_log(s.planner)
        assert log.count("the robot cannot fit this map") == 1, log
        lines = log.splitlines()
        warned = next(i for i, x in enumerate(lines) if "cannot fit" in x)
        assert "footprint" in lines[warned] and "robot_radius" in lines[warned]
        assert warned < next(i for i, x in enumerate(lines) if "map from 'map' ready" in x)
    finally:
        codes = s.close()
    assert codes == [0, 0], s.logs()
