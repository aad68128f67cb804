"""End to end over DDS (the node stacks: _node_stack.py; their fixtures: conftest.py).

Bad input on the wire and the error codes: bad requests and bad maps get an empty path
and the reason (both nodes name the same field of a bad map), no map yet (NO_MAP), no
route (NO_VALID_PATH); the next valid request succeeds.
"""
import math
import time

import numpy as np

from _node_stack import (SHORT, WAIT, STARTUP, _plan, _end, _episodes_since, _failure, _line,
                         _closed_stack)
from metareason_ros.nodes import conversions as conv


def _occupied_point(ws):
    col = int(np.argmax(ws.occupied.sum(axis=0)))  # inside the wall
    row = int(np.argmax(ws.occupied[:, col]))
    while not ws.occupied[row + 5, col]:
        row += 1
    x, y = ws.cell_to_world(col, row + 5)
    return float(x), float(y)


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
