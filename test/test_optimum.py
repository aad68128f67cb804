"""The lattice optimum: a verified path, as short as the problem allows, deterministic."""
import math

import numpy as np
import pytest

from metareason_ros.core.optimum.lattice import OptimumResult, combine, lattice_optimum
from metareason_ros.core.planning.planner import (PlannerSpec, PlanningContext, PlanningError,
                                                  RunConfig)
from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace

SQUARE = Robot(np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]))  # 2 m x 2 m


def _ctx(ws):
    return PlanningContext(ws, SQUARE)


def _open_map(wall_gap=None, size=60):
    occ = np.zeros((size, size), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    if wall_gap is not None:  # a vertical wall at x = 30 m with a gap of ``wall_gap`` cells
        occ[1:-1, 30] = True
        if wall_gap:
            occ[40:40 + wall_gap, 30] = False
    return Workspace(occ, 1.0, 0.0, 0.0)


def test_open_map_optimum_is_the_straight_line_to_the_goal_region():
    ctx = _ctx(_open_map())
    res = lattice_optimum(ctx, (10.0, 30.0, 0.0), (50.0, 30.0, 0.0), 1.0)
    # 40 m to the goal pose, 1 m of SE(2) tolerance: nothing shorter than 39 m exists
    assert res.source == "lattice"
    assert 39.0 - 1e-6 <= res.cost <= 39.0 * 1.01
    assert ctx.cspace.path_free(res.path)
    assert np.allclose(res.path[0], (10.0, 30.0, 0.0))
    end = res.path[-1]
    assert math.hypot(end[0] - 50.0, end[1] - 30.0) + 0.5 * abs(end[2]) <= 1.0 + 1e-9


def test_a_closed_wall_has_no_path_and_a_gap_is_found():
    closed = lattice_optimum(_ctx(_open_map(wall_gap=0)), (10, 20, 0), (50, 20, 0))
    assert closed.source == "none" and math.isnan(closed.cost) and len(closed.path) == 0
    ctx = _ctx(_open_map(wall_gap=12))
    res = lattice_optimum(ctx, (10.0, 20.0, 0.0), (50.0, 20.0, 0.0))
    straight = 40.0 - 1.0
    detour = math.hypot(20.0, 26.0) * 2 - 1.0  # via the gap (rows 40-51) and back down
    assert straight < res.cost < detour * 1.05
    assert ctx.cspace.path_free(res.path)
    assert np.max(res.path[:, 1]) > 35.0, "the path goes through the gap"


def test_deterministic_and_no_worse_than_a_sampling_planner(two_passage_problem,
                                                            two_passage_context):
    pr, ctx = two_passage_problem, two_passage_context
    a = lattice_optimum(ctx, pr.start, pr.goal)
    b = lattice_optimum(ctx, pr.start, pr.goal)
    assert a.cost == b.cost and np.array_equal(a.path, b.path)
    rrt = ctx.plan(pr.start, pr.goal, PlannerSpec("RRTstar"),
                   RunConfig(running_time=2.0, seed=1, clock="work"))
    assert rrt.status == "solved"
    assert a.cost <= rrt.cost * 1.005
    assert a.lattice_raw >= a.cost, "shortening never lengthens"


def test_bad_poses_are_refused_with_the_field():
    ctx = _ctx(_open_map())
    with pytest.raises(PlanningError, match="START_OUTSIDE_MAP"):
        lattice_optimum(ctx, (-5.0, 30.0, 0.0), (50.0, 30.0, 0.0))
    with pytest.raises(PlanningError, match="GOAL_OCCUPIED"):
        lattice_optimum(ctx, (10.0, 30.0, 0.0), (0.5, 30.0, 0.0))


def test_combine_takes_the_least_and_says_where_it_came_from():
    lat = OptimumResult(100.0, "lattice", 100.0, 104.0, math.inf, 10, 0.1)
    assert combine(lat, [101.0, None, math.inf]).source == "lattice"
    got = combine(lat, [99.0, 120.0])
    assert got.source == "sampling" and got.cost == 99.0 and got.sampling_cost == 99.0
    none = OptimumResult(math.nan, "none", math.inf, math.inf, math.inf, 0, 0.0)
    assert combine(none, [105.0]).cost == 105.0
    assert combine(none, []).source == "none"
    assert combine(lat, []).to_dict()["sampling_cost"] is None  # strict JSON: no inf
