"""The band-mode C-space map (linear in the map, updated incrementally) against the FFT cube.

Band mode must give every (yaw bin, cell) the class the cube gives, on the published
distributions' workspaces with the paper's L robot and on building maps at 0.05 m with a
0.5 m x 0.4 m base; an update must equal a fresh build of the changed map; a seeded work-clock
run must repeat exactly in either mode; and the planning worker builds a changed map in the
background while it goes on planning on the current one.
"""
import math
import threading
import time

import numpy as np
import pytest

from metareason_ros.offline.bench import maps
from metareason_ros.offline.generation import distributions
from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext, RunConfig
from metareason_ros.core.planning.worker import PlanningWorker
from metareason_ros.core.world.collision import BLOCKED, FREE, UNCERTAIN, CSpaceMap
from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace

BASE = Robot(np.array([[-0.25, -0.2], [0.25, -0.2], [0.25, 0.2], [-0.25, 0.2]]))


def _same_classes(ws, robot, **kw):
    cube = CSpaceMap.build(ws, robot, mode="cube", **kw)
    band = CSpaceMap.build(ws, robot, mode="band", **kw)
    assert band.mode == "band" and cube.mode == "cube"
    diff = cube.cube != band.cube
    assert not diff.any(), f"{int(diff.sum())} of {diff.size} states differ"
    np.testing.assert_array_equal(cube.passable(), band.passable())
    return cube, band


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(distributions.DISTRIBUTIONS))
def test_band_mode_classes_equal_the_cube_on_every_distribution(name):
    """One workspace of each built-in distribution, the L robot, every state compared."""
    _same_classes(distributions.sample(name, 11).workspace, Robot.l_shape())


@pytest.mark.parametrize("make", [maps.building, maps.scattered], ids=["building", "scattered"])
def test_band_mode_classes_equal_the_cube_on_a_building_map(make):
    ws = make(360, 0.05, seed=4)
    cube, band = _same_classes(ws, BASE)
    cells = band.cmap[1]
    # most cells are decided by clearance alone: that is what makes band mode small
    assert np.mean(cells != 3) > 0.6
    for k in (FREE, UNCERTAIN, BLOCKED):
        assert (cube.cube == k).any()
    assert band.nbytes < cube.nbytes / 8


def test_lookup_and_states_free_agree_between_modes():
    ws = maps.building(300, 0.05, seed=2)
    cube = CSpaceMap.build(ws, BASE, mode="cube")
    band = CSpaceMap.build(ws, BASE, mode="band")
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.5, 15.5, 20000)  # some off the map
    y = rng.uniform(-0.5, 15.5, 20000)
    yaw = rng.uniform(-math.pi, math.pi, 20000)
    np.testing.assert_array_equal(cube.lookup(x, y, yaw), band.lookup(x, y, yaw))
    np.testing.assert_array_equal(cube.free_states(x, y, yaw), band.free_states(x, y, yaw))
    a = np.column_stack((x, y, yaw))[:400]
    b = a + rng.normal(0, 0.3, a.shape)
    assert [cube.motion_free(p, q) for p, q in zip(a, b)] == \
        [band.motion_free(p, q) for p, q in zip(a, b)]


@pytest.mark.parametrize("fraction", [0.001, 0.01, 0.2])
def test_an_update_equals_a_fresh_build_of_the_changed_map(fraction):
    ws = maps.building(420, 0.05, seed=1)
    band = CSpaceMap.build(ws, BASE, mode="band")
    changed = maps.change(ws, fraction, seed=7)
    assert (changed.occupied != ws.occupied).any()
    upd = band.update(changed)
    fresh = CSpaceMap.build(changed, BASE, mode="band")
    for a, b in zip(upd.cmap, fresh.cmap):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(upd.occupied, fresh.occupied)
    # the old map is untouched (a worker may still be planning on it)
    again = CSpaceMap.build(ws, BASE, mode="band")
    np.testing.assert_array_equal(band.cmap[1], again.cmap[1])
    assert band.update(ws) is band  # unchanged content: nothing rebuilt


def test_an_update_of_another_frame_is_a_fresh_build():
    ws = maps.scattered(300, 0.05, seed=3)
    band = CSpaceMap.build(ws, BASE, mode="band")
    moved = Workspace(ws.occupied, 0.05, 1.0, 0.0)
    upd = band.update(moved)
    assert upd.origin_x == 1.0
    np.testing.assert_array_equal(upd.cmap[1], band.cmap[1])


def test_a_seeded_work_clock_run_repeats_exactly_in_band_mode():
    """The planner's answers do not depend on the storage: same profile, same path."""
    p = distributions.sample("two_passages", 5)
    robot = Robot.l_shape()
    out = []
    for mode in ("cube", "band"):
        cs = CSpaceMap.build(p.workspace, robot, mode=mode)
        ctx = PlanningContext(p.workspace, robot, cspace=cs)
        res = ctx.plan(p.start, p.goal, PlannerSpec("RRTstar"),
                       RunConfig(running_time=0.3, steps=30, clock="work", seed=3))
        out.append(res)
    a, b = out
    assert a.status == b.status
    np.testing.assert_array_equal(a.profile.costs, b.profile.costs)
    np.testing.assert_array_equal(a.path, b.path)


@pytest.mark.slow
def test_the_worker_plans_on_the_current_map_while_the_next_one_builds():
    """build_async returns at once; a plan started meanwhile runs on the map in use; on_done
    comes once the new map is in use; an unchanged map costs nothing; a map queued behind a
    build in progress and replaced before its turn is superseded."""
    ws = maps.building(1200, 0.05, seed=5)  # 1.4 M cells: band mode
    start, goal = (1.0, 1.0, 0.0), (6.0, 6.0, 1.0)
    worker = PlanningWorker(BASE)
    try:
        worker.build(ws)
        occ = ws.occupied.copy()
        occ[int(5.0 / 0.05):int(7.0 / 0.05), int(5.0 / 0.05):int(7.0 / 0.05)] = True
        closed = Workspace(occ, ws.resolution)
        done = threading.Event()
        result = {}

        def on_done(seconds, error):
            result.update(seconds=seconds, error=error, at=time.monotonic())
            done.set()

        t0 = time.monotonic()
        worker.build_async(closed, on_done)
        assert time.monotonic() - t0 < 5.0
        res = worker.plan(start, goal, PlannerSpec("RRTstar"),
                          RunConfig(running_time=0.3, steps=10, clock="work", seed=1))
        assert done.wait(60.0), "the new map was never reported built"
        assert result["error"] is None
        # the plan that was served either before or after the swap is valid for its map;
        # after on_done, the goal (now inside the new block) is refused
        assert res.status in ("solved", "timeout", "stopped") or res.path is not None
        with pytest.raises(Exception) as err:
            worker.check_pose(goal, "goal")
        assert getattr(err.value, "code", "") == "GOAL_OCCUPIED"
        assert worker.build(closed) == 0.0  # unchanged content
        calls = []
        worker.build_async(ws, lambda s, e: calls.append(("a", e)))
        worker.build_async(closed, lambda s, e: calls.append(("b", e)))
        worker.build_async(ws, lambda s, e: calls.append(("c", e)))
        deadline = time.monotonic() + 60
        while len(calls) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(calls) == 3, calls
        assert ("c", None) in calls
        assert all(e in (None, "superseded") for _, e in calls)
        worker.check_pose(goal, "goal")  # the newest map (open again) is in use
    finally:
        worker.close()
