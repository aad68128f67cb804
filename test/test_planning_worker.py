"""The planning worker process: same answers as planning in-process, stops, and crashes."""
import os
import signal
import time

import numpy as np
import pytest

from metareason_ros.core.planning import PlannerSpec, PlanningError, RunConfig, StopHandle
from metareason_ros.core.planning_worker import PlanningWorker, WorkerCrashed


@pytest.fixture(scope="module")
def worker(two_passage_problem):
    w = PlanningWorker()
    w.build(two_passage_problem.workspace)
    yield w
    w.close()


def test_worker_plans_exactly_like_the_core(worker, two_passage_context, two_passage_problem):
    """Under the work clock a seeded run repeats exactly, so the wire loses nothing."""
    p = two_passage_problem
    cfg = RunConfig(running_time=0.3, steps=30, seed=11, clock="work")
    seen, firsts = [], []
    res = worker.plan(p.start, p.goal, PlannerSpec("RRTstar"), cfg,
                      on_sample=lambda i, t, c: seen.append((i, t, c)),
                      on_first_solution=firsts.append)
    ref = two_passage_context.plan(p.start, p.goal, PlannerSpec("RRTstar"), cfg)
    assert res.status == ref.status == "solved" and res.stop_reason == "running_time"
    np.testing.assert_array_equal(res.profile.costs, ref.profile.costs)
    np.testing.assert_array_equal(res.path, ref.path)
    assert res.cost == ref.cost and res.work == ref.work
    # every decision step reached the caller's callback, in order, with the profile's values
    assert [s[0] for s in seen] == list(range(31))
    np.testing.assert_array_equal([s[2] for s in seen], res.profile.costs)
    assert firsts == [res.profile.costs[0]]


def test_worker_stops_on_request_and_reports_bad_poses(worker, two_passage_problem):
    p = two_passage_problem
    stop = StopHandle()

    def on_sample(i, t, c):
        if i == 5:
            stop.stop("metareasoner")

    res = worker.plan(p.start, p.goal, PlannerSpec("PRMstar"), RunConfig(running_time=2.0,
                      steps=100), stop=stop, on_sample=on_sample)
    assert res.status == "solved" and res.stop_reason == "metareasoner"
    assert 5 <= res.profile.stop_step <= 8
    with pytest.raises(PlanningError) as err:
        worker.check_pose((-10.0, 5.0, 0.0), "goal")
    assert err.value.code == "GOAL_OUTSIDE_MAP"
    with pytest.raises(PlanningError) as err:
        worker.plan(p.start, p.goal, PlannerSpec("RRTstar", {"nope": 1}), RunConfig(0.1, 5))
    assert err.value.code == "INVALID_PLANNER_PARAM"
    assert worker.alive  # errors are answers, not crashes


def test_a_killed_worker_fails_the_run_in_flight(two_passage_problem):
    p = two_passage_problem
    w = PlanningWorker()
    try:
        w.build(p.workspace)

        def kill_at(i, t, c):
            if i == 3:
                os.kill(w.pid, signal.SIGKILL)

        t0 = time.monotonic()
        with pytest.raises(WorkerCrashed) as err:
            w.plan(p.start, p.goal, PlannerSpec("RRTstar"), RunConfig(running_time=5.0,
                   steps=100), on_sample=kill_at)
        assert time.monotonic() - t0 < 4.0  # noticed at once, not at a timeout
        assert err.value.code == "PLANNER_CRASHED" and "exit code -9" in err.value.message
        assert not w.alive
        with pytest.raises(WorkerCrashed):
            w.check_pose(p.start, "start")
    finally:
        w.close()
