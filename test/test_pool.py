"""k planner instances per request (PlanningWorkerPool): real worker processes, real OMPL.

One stop decision stops every instance; the pool's profile is the best cost any instance has
reported at each of its steps (the elementwise best on the request's clock); the best path is
returned; an instance whose worker dies mid-request leaves the other's answer, and says so.
"""
import math
import os
import signal
import time

import numpy as np
import pytest

from metareason_ros.core.planning.planner import PlannerSpec, PlanningError, RunConfig
from metareason_ros.core.planning.pool import PlanningWorkerPool

pytestmark = pytest.mark.slow
CFG = RunConfig(running_time=1.5, steps=30, phase1_time=10.0, seed=4)


@pytest.fixture(scope="module")
def pool(two_passage_problem):
    p = PlanningWorkerPool(2)
    p.build(two_passage_problem.workspace)
    yield p
    p.close()


def test_one_decision_stops_both_instances_and_the_best_path_returns(pool, two_passage_problem):
    p = two_passage_problem
    seen = []

    def on_sample(step, t, cost):
        seen.append((step, t, cost))
        return step == 12  # the meta-reasoner's stop

    t0 = time.monotonic()
    res = pool.plan(p.start, p.goal, PlannerSpec("RRTstar"), CFG, on_sample=on_sample)
    took = time.monotonic() - t0
    assert res.status == "solved" and res.verified
    assert res.stop_reason == "policy"
    assert res.profile.stop_step == 12 and [s for s, _, _ in seen] == list(range(13))
    # both instances ran and were stopped: each reports its own final cost
    costs = [float(n.split("cost ")[1]) for n in res.notes if n.startswith("instance ")]
    assert len(costs) == 2
    assert res.cost == pytest.approx(min(costs), abs=1e-3)  # the notes round to 3 decimals
    # stopped at step 12 of 30: well before either instance's own (longer) running time
    assert took < res.profile.first_solution_time + CFG.running_time + 5.0
    # the instances are free again at once: a second request is served
    res2 = pool.plan(p.start, p.goal, PlannerSpec("RRTstar"), CFG,
                     on_sample=lambda s, t, c: s == 2)
    assert res2.status == "solved" and res2.profile.stop_step == 2


def test_the_profile_is_the_best_of_the_instances_at_each_step(pool, two_passage_problem):
    """Each published step is the elementwise minimum of the instances' best costs at that
    step (recorded per instance in the profile's meta); each instance's own never rises, and
    the returned path is the last step's best."""
    p = two_passage_problem
    published = []
    res = pool.plan(p.start, p.goal, PlannerSpec("RRTstar"),
                    RunConfig(running_time=1.0, steps=20, phase1_time=10.0, seed=9),
                    on_sample=lambda s, t, c: published.append(c) and False)
    prof = res.profile
    assert prof.stop_step == 20 and res.stop_reason == "running_time"
    per = np.array(prof.meta["instance_costs"])
    assert per.shape == (2, 21)
    np.testing.assert_array_equal(prof.costs[:21], per.min(axis=0))
    np.testing.assert_array_equal(published, per.min(axis=0))
    both = np.isfinite(per[:, 1:]) & np.isfinite(per[:, :-1])
    assert np.all((per[:, 1:] - np.where(both, per[:, :-1], 0.0))[both] <= 1e-9)
    assert np.isfinite(per[:, -1]).any()
    assert res.cost <= prof.costs[20] + 1e-6  # the best path, at least as good as reported
    assert len([n for n in res.notes if n.startswith("instance ")]) == 2


def test_a_dead_instance_leaves_the_other_answer_and_says_so(two_passage_problem):
    p = two_passage_problem
    pool = PlanningWorkerPool(2)
    try:
        pool.build(p.workspace)
        victim = pool.workers[1].pid

        def on_sample(step, t, cost):
            if step == 3:
                os.kill(victim, signal.SIGKILL)
            return False

        res = pool.plan(p.start, p.goal, PlannerSpec("RRTstar"),
                        RunConfig(running_time=1.0, steps=20, phase1_time=10.0, seed=2),
                        on_sample=on_sample)
        assert res.status == "solved" and res.verified
        dead = [n for n in res.notes if "failed" in n]
        assert len(dead) == 1 and f"pid {victim}" in dead[0] and "PLANNER_CRASHED" in dead[0]
        assert not pool.alive
    finally:
        pool.close()


def test_k_instances_need_the_steady_clock(pool, two_passage_problem):
    p = two_passage_problem
    with pytest.raises(PlanningError) as err:
        pool.plan(p.start, p.goal, PlannerSpec("RRTstar"),
                  RunConfig(running_time=0.2, steps=5, clock="work"))
    assert err.value.code == "INVALID_CONFIG" and "wall" in err.value.message
    with pytest.raises(ValueError):
        PlanningWorkerPool(0)
    assert math.isfinite(pool.build(p.workspace))  # unchanged map: nothing rebuilt


def _shared_maps(pid: int) -> set:
    """(file name, inode) of the shared map files a process has mapped."""
    out = set()
    with open(f"/proc/{pid}/maps", encoding="utf-8") as f:
        for line in f:
            parts = line.split()
            if len(parts) >= 6 and "metareason-map-" in parts[5]:
                out.add((parts[5].rsplit("/", 1)[-1], parts[4]))
    return out


def _inode(maps: set, name: str) -> set:
    return {inode for n, inode in maps if n == name}


def test_the_instances_map_one_copy_of_the_collision_structures():
    """A band-mode map (1.4 M cells) is built once: both workers map the same files (same
    inodes, their names already removed), plan on them, and after a change map the new ones;
    an unchanged map is not built or loaded again."""
    from metareason_ros.offline.bench import maps
    from metareason_ros.core.world.robot import Robot

    ws = maps.building(1200, 0.05, seed=5)
    base = Robot(np.array([[-0.25, -0.2], [0.25, -0.2], [0.25, 0.2], [-0.25, 0.2]]))
    pool = PlanningWorkerPool(2, base)
    try:
        pool.build(ws)
        a, b = (_shared_maps(pid) for pid in pool.pids)
        assert _inode(a, "pref.npy") and _inode(a, "cells.npy"), a
        assert a == b, (a, b)  # the same inodes: one copy in memory
        res = pool.plan((4.0, 4.0, 0.0), (12.0, 4.0, 0.0), PlannerSpec("RRTstar"),
                        RunConfig(running_time=0.3, steps=10, phase1_time=20.0, seed=1))
        assert res.status == "solved", res.stop_reason
        assert pool.build(ws) == 0.0  # unchanged: nothing built, nothing loaded
        assert _shared_maps(pool.pids[0]) == a
        pool.build(maps.change(ws, 0.01, seed=3))
        a2, b2 = (_shared_maps(pid) for pid in pool.pids)
        assert a2 == b2, (a2, b2)
        assert len(_inode(a2, "pref.npy")) == 1 and _inode(a2, "pref.npy") != _inode(a, "pref.npy")
        assert not any(os.scandir("/dev/shm")) or not [
            e for e in os.scandir("/dev/shm") if e.name.startswith("metareason-map-")]
    finally:
        pool.close()
