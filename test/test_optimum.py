"""The lattice optimum: a verified path, as short as the problem allows, deterministic."""
import math

import numpy as np
import pytest

from metareason_ros.offline.optimum.lattice import OptimumResult, combine, lattice_optimum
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


def test_vertex_moves_and_partial_shortcuts_straighten_a_bent_path():
    """A path bent away from the straight line on an open map: the single-vertex moves and the
    partial shortcuts (each alone) shorten it toward the straight line, never into a wall."""
    from metareason_ros.offline.optimum import _search

    ctx = _ctx(_open_map())
    cs = ctx.cspace
    args = cs.kernel_args()
    bent = np.array([[10.0, 30.0, 0.0], [20.0, 40.0, 0.8], [30.0, 45.0, -0.8],
                     [40.0, 40.0, 0.8], [50.0, 30.0, 0.0]])
    before = _search.se2_length(bent)
    moved = bent
    for sigma in (4.0, 2.0, 1.0, 0.5):
        moved = _search.perturb(*args, moved, 3000, 5, sigma)
    partial = _search.partial_shortcut(*args, bent, 3000, 5)
    for path in (moved, partial):
        assert np.allclose(path[0], bent[0]) and np.allclose(path[-1], bent[-1])
        assert cs.path_free(path)
        assert _search.se2_length(path) < 0.95 * before
    assert _search.se2_length(moved) < 40.0 * 1.02  # near the straight 40 m line


def test_both_searches_find_the_turning_direction_a_weighted_one_misses():
    """two_passages workspace 0 of the published data: the weighted search alone ends turning
    the other way and stays 1.6% above a 20 s RRT* run (324.78); the plain search beside it
    finds the shorter direction."""
    import os

    from metareason_ros.offline.generation.datasets import dataset_robot, load_dataset

    ds = load_dataset(os.path.join(os.path.dirname(__file__), "..", "data", "published",
                                   "two_passages"))
    w = ds.workspaces[0]
    ctx = PlanningContext(ds.workspace(0), dataset_robot(ds))
    weighted = lattice_optimum(ctx, w["start"], w["goal"], seed=1, weights=(1.05,))
    both = lattice_optimum(ctx, w["start"], w["goal"], seed=1)
    assert weighted.cost > 324.78 * 1.01
    assert both.cost <= 324.78 * 1.005 and both.cost <= weighted.cost
    assert ctx.cspace.path_free(both.path)
