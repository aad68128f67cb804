"""Long routes through doors on a building map of 4 M cells (guided sampling, core/planning),
and the relaxed route the guide follows (core/world/relaxed.py). Results, not times: the
speed is `metareason bench routes`."""
import math

import numpy as np
import pytest

from metareason_ros.core.planning.planner import (GUIDE_AUTO_CELLS, PlannerSpec,
                                                  PlanningContext, RunConfig, default_params,
                                                  guide_for)
from metareason_ros.core.world.collision import exact_collides
from metareason_ros.core.world.relaxed import coarse_passable, coarsening, relaxed_route
from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.offline.bench.maps import building

BASE = Robot(np.array([[-0.25, -0.2], [0.25, -0.2], [0.25, 0.2], [-0.25, 0.2]]))


def test_the_relaxed_route_goes_through_the_door_or_proves_there_is_none():
    occ = np.zeros((40, 60), bool)
    occ[:, 30] = True  # a wall at x = 30 with one door, rows 5-7
    occ[5:8, 30] = False
    passable = ~occ
    route = relaxed_route(passable, 1.0, np.array([5.5, 30.5]), np.array([55.5, 30.5]), 0.5,
                          0.0, 0.0)
    assert route is not None
    assert np.allclose(route[0], (5.5, 30.5)) and np.allclose(route[-1], (55.5, 30.5))
    crossing = route[np.argmin(np.abs(route[:, 0] - 30.5))]
    assert 5.0 <= crossing[1] <= 8.0  # through the door
    steps = np.hypot(*np.diff(route[1:-1], axis=0).T)
    assert np.all(steps <= math.sqrt(2) + 1e-9)  # 8-connected cells
    occ[5:8, 30] = True  # door shut: no route, which proves no path
    assert relaxed_route(~occ, 1.0, np.array([5.5, 30.5]), np.array([55.5, 30.5]), 0.5,
                         0.0, 0.0) is None


def test_coarsening_keeps_a_relaxation():
    """A block is passable where any of its cells is, so a fine route always has a coarse one."""
    rng = np.random.default_rng(3)
    fine = rng.random((37, 53)) < 0.3
    coarse = coarse_passable(fine.astype(np.uint8), 4)
    assert coarse.shape == (10, 14)
    for r, c in zip(*np.nonzero(fine)):
        assert coarse[r // 4, c // 4]
    assert coarsening((4000, 4000)) == 4 and coarsening((500, 500)) == 1


def test_the_range_cap_and_the_guide_leave_the_papers_maps_as_they_were():
    assert default_params("RRTstar", 500.0, 1.0) == {"range": pytest.approx(100.0)}
    assert default_params("RRTstar", 16.0, 0.05) == {"range": pytest.approx(3.2)}
    assert default_params("RRTstar", 200.0, 0.05) == {"range": pytest.approx(5.0)}
    paper = Workspace(np.zeros((500, 500), bool), 1.0)
    big = Workspace(np.zeros((600, 600), bool), 0.05)
    assert 500 * 500 <= GUIDE_AUTO_CELLS
    assert not guide_for("auto", paper) and guide_for("auto", big)
    assert guide_for("on", paper) and not guide_for("off", big)
    with pytest.raises(ValueError, match="guide"):
        guide_for("sometimes", paper)


@pytest.fixture(scope="module")
def floor():
    ws = building(2000, 0.05, door_m=1.2, seed=3)  # 100 m x 100 m, 8 m rooms, 4 M cells
    return ws, PlanningContext(ws, BASE)


@pytest.mark.slow
@pytest.mark.parametrize("planner", ["RRTstar", "PRMstar", "LazyPRMstar"])
def test_a_long_route_through_doors_is_solved_with_the_guide(floor, planner):
    ws, ctx = floor
    start, goal = (4.3, 4.1, 0.0), (92.2, 91.7, 1.0)  # opposite corners: about 10 rooms
    res = ctx.plan(start, goal, PlannerSpec(planner),
                   RunConfig(running_time=0.5, phase1_time=10.0, seed=2, guide=True,
                             exact_goal=True, path_resolution=0.1))
    assert res.status == "solved" and res.verified, res.stop_reason
    path = res.path
    assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
    straight = math.hypot(goal[0] - start[0], goal[1] - start[1])
    assert straight <= res.cost < 1.6 * straight  # through doors, not a maze walk
    sample = path[:: max(1, len(path) // 400)]
    assert not any(exact_collides(ws, BASE, *p) for p in sample)


@pytest.mark.slow
def test_a_walled_in_goal_is_no_route_at_once(floor):
    ws, _ = floor
    occ = ws.occupied.copy()
    occ[1700:1860, 1700:1706] = occ[1700:1860, 1854:1860] = True  # a closed 8 m box
    occ[1700:1706, 1700:1860] = occ[1854:1860, 1700:1860] = True
    boxed = Workspace(occ, ws.resolution)
    ctx = PlanningContext(boxed, BASE)
    res = ctx.plan((4.3, 4.1, 0.0), (89.0, 89.0, 0.0), PlannerSpec("RRTstar"),
                   RunConfig(running_time=0.5, phase1_time=30.0, guide=True))
    assert res.status == "no_solution" and res.stop_reason == "no_route"
    assert res.seconds < 30.0  # answered from the relaxed search, not by a phase-1 timeout
