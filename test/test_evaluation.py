"""The evaluation protocol's arithmetic: utilities scored with the reference optimum, CIs, G."""
import math

import numpy as np

from metareason_ros.offline.evaluation.scoring import (ci95, evaluate, gap_closed, gap_closed_ci,
                                                     summarise)
from metareason_ros.core.policies.simple import FixedTimePolicy, RandomStopPolicy
from metareason_ros.offline.training.synthetic_profiles import synthetic_profiles


def test_gap_and_ci_by_hand():
    assert gap_closed(0.5, 0.4, 0.6) == 0.5
    assert math.isnan(gap_closed(0.5, 0.4, 0.4))
    u = np.array([1.0, 2.0, 3.0, 4.0])
    assert math.isclose(ci95(u), 1.96 * np.std(u, ddof=1) / 2)
    # one sample per workspace: the clustered CI is the plain one
    assert math.isclose(ci95(u, [7, 3, 5, 1]), ci95(u))
    # four runs per workspace that agree within a workspace carry the information of one
    # sample per workspace, not of four: the clustered CI is twice the naive one
    x = np.repeat(u, 4)
    groups = np.repeat([0, 1, 2, 3], 4)
    assert math.isclose(ci95(x, groups), ci95(u), rel_tol=1e-12)
    assert ci95(x, groups) > 1.9 * ci95(x)


def test_gap_closed_interval_resamples_workspaces():
    rng = np.random.default_rng(0)
    groups = np.repeat(np.arange(40), 4)
    base = rng.normal(0.0, 0.1, 40)[groups]
    oracle = base + 0.1
    method = base + 0.05 + rng.normal(0, 0.02, len(groups))  # G about 0.5
    lo, hi = gap_closed_ci(method, base, oracle, groups)
    g = gap_closed(method.mean(), base.mean(), oracle.mean())
    assert lo < g < hi and 0.0 < hi - lo < 0.3
    assert gap_closed_ci(method, base, oracle, groups) == [lo, hi]  # seeded


def test_evaluate_scores_with_reference_optimum_and_reports_g():
    data = synthetic_profiles(6, 5, steps=40, seed=4)
    train, test = data.split_by_workspace(0.5, seed=0)
    # the policies are told a wrong optimum; scoring must still use the reference one
    told = test.with_predicted(test.optimum * 0.8)
    ft = FixedTimePolicy.fit(train, [0.6])
    res = evaluate({"fixed_time": ft, "random": RandomStopPolicy(1)}, told, [0.6])["0.6"]
    ft.reset(told.contexts(0.6)[0])
    u = told.utilities(0.6)[:, ft.value]
    assert math.isclose(res["fixed_time"]["mean"], u.mean())
    assert res["fixed_time"]["G_fixed_time"] == 0.0
    assert math.isclose(res["oracle"]["G_fixed_time"], 1.0)
    assert res["oracle"]["mean"] >= max(r["mean"] for r in res.values())
    s = summarise({"p": {"0.6": res}}, "random")
    assert s["cells"] == 1 and math.isclose(s["mean_G_fixed_time"], res["random"]["G_fixed_time"])
