"""The planning worker process: same answers as planning in-process, stops, and crashes."""
import os
import signal
import threading

import numpy as np
import pytest

from metareason_ros.core.planning.planner import PlannerSpec, PlanningError, RunConfig, StopHandle
from metareason_ros.core.planning.worker import PlanningWorker, WorkerCrashed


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

    # the work clock: the worker runs on while the stop crosses to it, however loaded the
    # machine; it ends with the stop's reason, after step 5 and before its running time
    res = worker.plan(p.start, p.goal, PlannerSpec("PRMstar"),
                      RunConfig(running_time=20.0, steps=100, clock="work"), stop=stop,
                      on_sample=on_sample)
    assert res.status == "solved" and res.stop_reason == "metareasoner"
    assert 5 <= res.profile.stop_step < 100
    assert np.isnan(res.profile.costs[res.profile.stop_step + 1:]).all()
    with pytest.raises(PlanningError) as err:
        worker.check_pose((-10.0, 5.0, 0.0), "goal")
    assert err.value.code == "GOAL_OUTSIDE_MAP"
    with pytest.raises(PlanningError) as err:
        worker.plan(p.start, p.goal, PlannerSpec("RRTstar", {"nope": 1}), RunConfig(0.1, 5))
    assert err.value.code == "INVALID_PLANNER_PARAM"
    assert worker.alive  # errors are answers, not crashes


def test_an_exception_inside_the_worker_is_a_planner_error_answer(worker, two_passage_problem):
    """README: PLANNER_ERROR is an exception inside the worker, with its message; the worker
    lives on with the map it had. (A request the node cannot send: a build without its
    header fields.)"""
    with pytest.raises(PlanningError) as err:
        worker._request({"op": "build"}, {"occupied": np.zeros((4, 4), np.uint8)}, 60.0)
    assert err.value.code == "PLANNER_ERROR" and "KeyError" in err.value.message
    assert "resolution" in err.value.message
    assert worker.alive
    with pytest.raises(PlanningError) as err:
        worker.check_pose((-10.0, 5.0, 0.0), "start")
    assert err.value.code == "START_OUTSIDE_MAP"  # still the two-passage map
    worker.check_pose(two_passage_problem.start, "start")


def test_a_killed_worker_fails_the_run_in_flight(two_passage_problem):
    """The caller notices the death at once, not at the run's end or the hang timeout: the run
    has an hour of work left (the hang timeout is three hours) and the call still returns."""
    p = two_passage_problem
    w = PlanningWorker()
    try:
        w.build(p.workspace)

        def kill_at(i, t, c):
            if i == 3:
                os.kill(w.pid, signal.SIGKILL)

        outcome = {}

        def call():
            try:
                w.plan(p.start, p.goal, PlannerSpec("RRTstar"),
                       RunConfig(running_time=3600.0, steps=100_000, clock="work"),
                       on_sample=kill_at)
                outcome["returned"] = True
            except WorkerCrashed as exc:
                outcome["error"] = exc

        thread = threading.Thread(target=call, daemon=True)
        thread.start()
        thread.join(120)  # generous: only a caller waiting for a timeout takes longer
        assert not thread.is_alive(), "plan() still waiting after the worker was killed"
        err = outcome.get("error")
        assert err is not None, outcome
        assert err.code == "PLANNER_CRASHED" and "exit code -9" in err.message
        assert not w.alive
        with pytest.raises(WorkerCrashed):
            w.check_pose(p.start, "start")
    finally:
        w.close()
