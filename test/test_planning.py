"""Real OMPL runs on the two-passage map: profiles, improvements, stopping, verification."""
import math
import subprocess
import sys
import threading

import numpy as np
import pytest

from metareason_ros.core.world.collision import exact_collides, interpolate_se2
from metareason_ros.core.planning.planner import PlannerSpec, PlanningError, RunConfig, StopHandle

pytestmark = pytest.mark.slow


def _exact_path_ok(ws, robot, path):
    for a, b in zip(path[:-1], path[1:]):
        for p in interpolate_se2(a, b, 1.0, 0.03):
            if exact_collides(ws, robot, *p):
                return False
    return True


@pytest.mark.parametrize("planner", ["RRTstar", "PRMstar", "LazyPRMstar"])
def test_profile_improves_and_path_is_collision_free(planner, two_passage_problem,
                                                    two_passage_context):
    pr, ctx = two_passage_problem, two_passage_context
    # the work clock and a seed: the same run on a loaded machine as on an idle one
    res = ctx.plan(pr.start, pr.goal, PlannerSpec(planner),
                   RunConfig(running_time=2.5, seed=3, clock="work"))
    assert res.status == "solved" and res.stop_reason == "running_time"
    prof = res.profile
    assert len(prof.costs) == 201 and prof.stop_step == 200
    assert np.all(np.isfinite(prof.costs)) and np.all(np.isfinite(prof.times))
    assert np.all(np.diff(prof.costs) <= 1e-9), "best cost never increases"
    assert np.all(np.diff(prof.times) >= 0) and prof.times[0] == 0.0
    assert np.all(prof.times >= prof.nominal_times() - 1e-9), "no sample before its step"
    assert prof.costs[-1] < prof.costs[0], "at least one improvement after the first solution"
    assert math.isclose(res.cost, prof.costs[-1], rel_tol=1e-5)
    assert res.verified and _exact_path_ok(ctx.workspace, ctx.robot, res.path)
    assert np.allclose(res.path[0], pr.start, atol=1e-6)
    assert np.hypot(*(res.path[-1][:2] - np.asarray(pr.goal[:2]))) <= 1.0


@pytest.mark.parametrize("planner", ["RRTstar", "PRMstar", "LazyPRMstar", "BITstar"])
def test_stop_request_from_another_thread_ends_run_early(planner, two_passage_problem,
                                                          two_passage_context):
    """StopHandle.stop() from another thread ends solve(): the run returns with reason
    'stopped' long before its running time, and the steps after the stop are NaN. On the work
    clock, so a loaded machine changes nothing; how fast the stop lands is `metareason bench`'s
    stop_latency_ms, not a test bound."""
    pr, ctx = two_passage_problem, two_passage_context
    stop = StopHandle()
    reached = threading.Event()
    T = 200

    def on_sample(step, t, cost):  # the solving thread only signals; another thread stops
        if step == 5:
            reached.set()
        return False

    stopper = threading.Thread(target=lambda: reached.wait(600) and stop.stop(), daemon=True)
    stopper.start()
    # a run that ignored the stop would plan its 20 s of work and end with "running_time"
    res = ctx.plan(pr.start, pr.goal, PlannerSpec(planner),
                   RunConfig(running_time=20.0, steps=T, seed=4, clock="work"),
                   stop=stop, on_sample=on_sample)
    stopper.join(5)
    assert res.status == "solved" and res.stop_reason == "stopped"
    assert stop.requested_at is not None and res.solve_returned_at >= stop.requested_at
    prof = res.profile
    k = prof.stop_step
    assert 5 <= k < T  # after the step that triggered it, before the running time
    # Documented: steps after the stop were never observed and are NaN.
    assert np.all(np.isfinite(prof.costs[:k + 1])) and np.all(np.isnan(prof.costs[k + 1:]))
    assert np.all(np.isnan(prof.times[k + 1:]))
    assert res.cost <= prof.costs[k] + 1e-6 and res.verified


def test_policy_callback_stops_at_its_step(two_passage_problem, two_passage_context):
    pr, ctx = two_passage_problem, two_passage_context
    seen = []

    def on_sample(step, t, cost):
        seen.append(step)
        return step == 37

    res = ctx.plan(pr.start, pr.goal, PlannerSpec("RRTstar"),
                   RunConfig(running_time=4.0, clock="work"), on_sample=on_sample)
    assert res.stop_reason == "policy" and res.profile.stop_step == 37
    assert seen == list(range(38))


def test_work_clock_is_reproducible(two_passage_problem, two_passage_context):
    pr, ctx = two_passage_problem, two_passage_context
    cfg = RunConfig(running_time=0.3, steps=30, seed=11, clock="work")
    a = ctx.plan(pr.start, pr.goal, PlannerSpec("RRTstar"), cfg)
    b = ctx.plan(pr.start, pr.goal, PlannerSpec("RRTstar"), cfg)
    assert np.array_equal(a.profile.costs, b.profile.costs)
    assert np.array_equal(a.path, b.path)


@pytest.mark.parametrize("planner,model", [("LazyPRMstar", "v2"), ("LazyPRMstar", "v3"),
                                           ("PRMstar", "v3")])
def test_the_roadmap_clocks_are_their_counters_through_the_work_model(
        two_passage_problem, two_passage_context, planner, model):
    """The work clock read at each step is WorkModel.seconds of the run's counters; the counters
    only grow; Lazy PRM* removes vertices that fail their checks on this map, and every PRM*
    slice is charged its roadmap's search."""
    from metareason_ros.core.planning.planner import work_model

    pr, ctx = two_passage_problem, two_passage_context
    seen = []

    def on_sample(step, t, cost):
        seen.append((t, ctx.run_in_progress.counters()))

    cfg = RunConfig(running_time=0.5, steps=25, seed=3, clock="work", work_model=model)
    ctx.plan(pr.start, pr.goal, PlannerSpec(planner), cfg, on_sample=on_sample)
    assert ctx.run_in_progress is None and len(seen) >= 20
    m = work_model(planner, model)
    clocks = np.array([m.seconds(**c) for _, c in seen])
    rel = np.array([t for t, _ in seen])
    # the profile's times are clock readings relative to the first solution's
    assert np.allclose(np.diff(clocks), np.diff(rel), atol=1e-9)
    for key in seen[-1][1]:
        v = np.array([c[key] for _, c in seen])
        assert (np.diff(v) >= 0).all(), key
    last = seen[-1][1]
    if planner == "LazyPRMstar":
        assert last["removals"] > 0 and last["live_search"] > 0 and last["slice_search"] == 0
    else:
        assert last["slice_search"] > 0 and last["removals"] == last["live_search"] == 0


def test_the_rrt_star_range_defaults_to_a_fifth_of_the_map(two_passage_problem,
                                                            two_passage_context):
    """One rule on every map, so generate, plan and the node run the same planner: 100 m on the
    paper's 500 m maps (a seeded run with the default repeats one given range=100 exactly, and
    differs from range=40), 3.2 m on a 16 m building; planners without a range get none."""
    from metareason_ros.core.planning.planner import default_params

    assert default_params("RRTstar", 16.0) == {"range": pytest.approx(3.2)}
    assert default_params("PRMstar", 16.0) == {} and PlannerSpec("RRTstar").params == {}
    pr, ctx = two_passage_problem, two_passage_context
    cfg = RunConfig(running_time=0.3, steps=30, seed=5, clock="work")
    default = ctx.plan(pr.start, pr.goal, PlannerSpec("RRTstar"), cfg)
    given = ctx.plan(pr.start, pr.goal, PlannerSpec("RRTstar", {"range": 100.0}), cfg)
    shorter = ctx.plan(pr.start, pr.goal, PlannerSpec("RRTstar", {"range": 40.0}), cfg)
    assert np.array_equal(default.path, given.path)
    assert np.array_equal(default.profile.costs, given.profile.costs, equal_nan=True)
    assert not np.array_equal(default.path, shorter.path)


def test_cpu_clock_counts_this_process_cpu_time(two_passage_problem, two_passage_context):
    """The "cpu" clock: phase 2 lasts running_time seconds of the process's CPU time, whatever
    else the machine runs (long reference runs use it)."""
    import time

    pr, ctx = two_passage_problem, two_passage_context
    cpu0 = time.process_time()
    res = ctx.plan(pr.start, pr.goal, PlannerSpec("RRTstar"),
                   RunConfig(running_time=0.5, steps=10, seed=2, clock="cpu"))
    used = time.process_time() - cpu0
    assert res.status == "solved" and res.stop_reason == "running_time"
    assert res.profile.times[-1] == pytest.approx(0.5, abs=0.05)  # the profile's own clock
    assert used >= 0.5  # phase 1 + 0.5 s of phase 2, all on this process's CPU
    with pytest.raises(PlanningError, match="'wall', 'work' or 'cpu'"):
        RunConfig(clock="gpu")


@pytest.mark.parametrize("start, code", [
    ((-10.0, 250.0, 0.0), "START_OUTSIDE_MAP"),
    ((float("nan"), 250.0, 0.0), "START_INVALID"),
])
def test_bad_start_poses(start, code, two_passage_problem, two_passage_context):
    with pytest.raises(PlanningError) as err:
        two_passage_context.plan(start, two_passage_problem.goal)
    assert err.value.code == code


def test_occupied_goal_and_unknown_planner(two_passage_problem, two_passage_context):
    ws = two_passage_context.workspace
    rows, cols = np.nonzero(ws.occupied)
    x, y = ws.cell_to_world(cols[len(cols) // 2], rows[len(rows) // 2])
    with pytest.raises(PlanningError) as err:
        two_passage_context.plan(two_passage_problem.start, (float(x), float(y), 0.0))
    assert err.value.code == "GOAL_OCCUPIED"
    with pytest.raises(PlanningError, match="UNKNOWN_PLANNER"):
        PlannerSpec("RRTconnectish")
    with pytest.raises(PlanningError, match="no parameter 'rnage'"):
        two_passage_context.plan(two_passage_problem.start, two_passage_problem.goal,
                                 PlannerSpec("RRTstar", {"rnage": 5}))


def test_process_that_imported_the_core_exits_cleanly():
    code = ("from metareason_ros.offline.generation.distributions import two_passages\n"
            "from metareason_ros.core.planning.planner import PlanningContext, RunConfig, PlannerSpec\n"
            "pr = two_passages(1); ctx = PlanningContext(pr.workspace)\n"
            "r = ctx.plan(pr.start, pr.goal, PlannerSpec('RRTstar'), RunConfig(0.2, steps=10))\n"
            "print(r.status)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "solved"


def test_bench_clock_reruns_each_seeded_run_and_keeps_its_least_cpu_time(tmp_path):
    """The same seeded work-clock run repeats the same work (same clock reading), so the bench
    may keep the least of its CPU times: the figure least touched by a noisy host."""
    import json

    from metareason_ros.core.planning.planner import WORK_MODEL

    out = tmp_path / "clock.json"
    proc = subprocess.run([sys.executable, "-m", "metareason_ros.cli.main", "bench", "clock",
                           "--planners", "LazyPRMstar", "--budgets", "0.2", "0.4",
                           "--problems", "1", "--repeats", "2", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    d = json.loads(out.read_text())
    assert d["repeats"] == 2 and len(d["runs"]) == 2
    for run in d["runs"]:
        assert len(run["cpu_s_all"]) == 2 and run["cpu_s"] == min(run["cpu_s_all"]) > 0
        assert run["ratio"] == pytest.approx(run["cpu_s"] / run["clock_s"], rel=1e-3)
    per = d["summary"][WORK_MODEL]["LazyPRMstar"]
    assert per["0.2"]["vs_0.2s_median"] == 1.0 and per["0.4"]["vs_0.2s_median"] > 0
