"""The recorded profile is the planner's: PRM*'s cost at step i is the best path its roadmap
holds when step i ends, not a solution list's arbitrary entry (which made every PRM* profile
improve at the same steps: 16, 32, 68, 128, ...)."""
import math

import numpy as np
import pytest

from metareason_ros.offline.generation import distributions
from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext, RunConfig

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def prm_profiles():
    out = []
    for env, seed in (("forest", 1001), ("forest", 1002), ("two_passages", 1003),
                      ("two_passages", 1004)):
        pr = distributions.sample(env, seed)
        ctx = PlanningContext(pr.workspace)
        for run_seed in (7, 8):
            res = ctx.plan(pr.start, pr.goal, PlannerSpec("PRMstar"),
                           RunConfig(running_time=1.0, steps=200, clock="work", seed=run_seed))
            assert res.status == "solved"
            out.append(res.profile.costs)
    return out


def _improvement_steps(costs):
    return np.flatnonzero(np.diff(costs) < -1e-9) + 1


def test_prm_profiles_do_not_follow_a_schedule(prm_profiles):
    steps = np.concatenate([_improvement_steps(c) for c in prm_profiles])
    assert len(steps) >= 4 * len(prm_profiles), "PRM* keeps improving within 1 s"
    on_16 = np.mean(steps % 16 == 0)
    # chance is 1/16; the staircase recorder put 60-80% of these runs' improvements there
    assert on_16 <= 0.25, f"{on_16:.0%} of improvements on multiples of 16 steps"
    first = [int(_improvement_steps(c)[0]) for c in prm_profiles if len(_improvement_steps(c))]
    top = max(first.count(s) for s in set(first))
    assert top <= len(first) // 2, f"first improvements pile up on one step: {first}"


def test_prm_stop_returns_the_roadmaps_best_path_at_that_step(two_passage_problem,
                                                               two_passage_context):
    """Stopped at step 40 by the policy, PRM* returns a path whose cost is the profile's cost at
    step 40, the least of all the solutions the run saw."""
    pr, ctx = two_passage_problem, two_passage_context
    seen = []

    def on_sample(step, t, cost):
        seen.append(cost)
        return step == 40

    res = ctx.plan(pr.start, pr.goal, PlannerSpec("PRMstar"),
                   RunConfig(running_time=1.0, steps=200, clock="work", seed=11),
                   on_sample=on_sample)
    assert res.status == "solved" and res.stop_reason == "policy"
    assert res.profile.stop_step == 40
    assert math.isclose(res.cost, res.profile.costs[40], rel_tol=1e-9)
    assert math.isclose(res.cost, min(seen), rel_tol=1e-9)
    assert res.verified and ctx.cspace.path_free(res.path)
