"""The stopping analysis: the variance decomposition on data whose answer is known, and the
continuation learner's rule reads only the past."""
import numpy as np
import pytest

from metareason_ros.offline.evaluation.variance import variance_components, within_share_ci
from metareason_ros.offline.studies import stopping as sa


def _groups(sizes):
    return np.repeat(np.arange(len(sizes)), sizes)


def test_components_match_the_generating_variances():
    # y = a_workspace + e_seed with var(a) = 1, var(e) = 3: within share 0.75
    rng = np.random.default_rng(0)
    g = _groups(rng.integers(2, 7, 4000))  # unbalanced, 2-6 runs per workspace
    y = rng.normal(0, 1, g.max() + 1)[g] + rng.normal(0, np.sqrt(3), len(g))
    vc = variance_components(y, g)
    assert vc["within_share"] == pytest.approx(0.75, abs=0.02)
    assert vc["var_between"] == pytest.approx(1.0, abs=0.08)
    assert vc["var_within"] == pytest.approx(3.0, abs=0.08)
    # the plain SS split counts the group means' seed noise as between: a larger between part
    assert vc["ss_within_share"] < vc["within_share"]
    lo, hi = within_share_ci(y, g, n_boot=200, seed=1)
    assert lo < 0.75 < hi and hi - lo < 0.06


def test_exact_sums_of_squares_on_a_small_case():
    # groups {1, 3} and {5, 7, 9}: means 2 and 7, grand 5; SSW = 2 + 8 = 10, SSB = 2*9 + 3*4 = 30
    y = np.array([1.0, 3.0, 5.0, 7.0, 9.0])
    g = np.array([0, 0, 1, 1, 1])
    vc = variance_components(y, g)
    msw, msb = 10 / 3, 30 / 1
    n0 = (5 - (4 + 9) / 5) / 1
    assert vc["var_within"] == pytest.approx(msw)
    assert vc["var_between"] == pytest.approx((msb - msw) / n0)
    assert vc["ss_within_share"] == pytest.approx(10 / 40)
    assert vc["n0"] == pytest.approx(n0)


def test_the_two_extremes():
    g = _groups([4] * 50)
    per_ws = np.arange(50, dtype=float)[g]  # constant within each workspace: no seed variance
    assert variance_components(per_ws, g)["within_share"] == 0.0
    seeds = np.tile(np.arange(4, dtype=float), 50)  # equal workspace means: no map variance
    vc = variance_components(seeds, g)
    assert vc["between_share"] == 0.0 and vc["within_share"] == 1.0


def test_bad_input_names_the_problem():
    with pytest.raises(ValueError, match="2 groups"):
        variance_components([1.0, 2.0], [0, 0])
    with pytest.raises(ValueError, match="NaN"):
        variance_components([1.0, np.nan, 2.0, 3.0], [0, 0, 1, 1])


def test_features_at_a_step_see_no_later_sample():
    rng = np.random.default_rng(3)
    lv = np.maximum.accumulate(rng.integers(0, 31, (5, 41)), axis=1)
    X = sa.past_features(lv, np.full(5, 0.4), np.full(5, 10.0), 30, 40)
    for i in (0, 7, 25):
        lv2 = lv.copy()
        lv2[:, i + 1:] = 30  # a different future
        X2 = sa.past_features(lv2, np.full(5, 0.4), np.full(5, 10.0), 30, 40)
        np.testing.assert_array_equal(X[:, :i + 1], X2[:, :i + 1])
        assert not np.array_equal(X[:, i + 1:], X2[:, i + 1:])


def test_follow_values_is_the_utility_of_the_next_stop():
    U = np.array([[0.0, 1.0, 2.0, 3.0, 4.0]])
    stop = np.array([[False, False, True, False, True]])
    # after step 0 or 1 the rule stops at 2; after 2 or 3, at 4 (the last step always stops)
    np.testing.assert_array_equal(sa.follow_values(U, stop), [[2.0, 2.0, 4.0, 4.0, 4.0]])
    assert sa.first_stop(stop).tolist() == [2]


def test_workspace_fixed_time_leaves_the_run_out():
    from metareason_ros.offline.training.profilesets import ProfileSet

    # two runs on one map: run 0 improves at step 1, run 1 at step 3 (costs 10 -> 0)
    costs = np.array([[10.0, 0, 0, 0, 0], [10.0, 10, 10, 0, 0]])
    data = ProfileSet(costs, 0.0, 0.0, [7, 7], levels=10)
    # each run is given the other's best stop
    assert sa.workspace_fixed_time_loo(data, 0.8).tolist() == [3, 1]


def _telltale_profiles(n: int, seed: int):
    """Half the runs (by seed, not by map) rise a little at step 3 and jump to the optimum at
    step 60; the others stay at half quality from step 1. The past tells them apart at step 3."""
    from metareason_ros.offline.training.profilesets import ProfileSet

    rng = np.random.default_rng(seed)
    late = rng.random(n) < 0.5
    costs = np.full((n, 101), 50.0)
    costs[:, 0] = 100.0
    costs[late, 3:] = 46.0
    costs[late, 60:] = 0.0
    return ProfileSet(costs, 0.0, 0.0, np.arange(n) // 2, levels=30)


def test_the_learner_reads_a_telltale_that_fixed_time_cannot():
    pytest.importorskip("lightgbm")
    fit, val, test = (_telltale_profiles(n, s) for n, s in ((200, 0), (100, 1), (100, 2)))
    w = 0.8
    best = sa.tune(fit, val, w, (sa.TreeConfig(15, 50),), rounds=2, seed=0)
    pol = sa.ContinuationPolicy({w: (best["model"], best["tau"])})
    stops = pol.stop_steps(test.costs, test.contexts(w))
    U = test.utilities(w)
    u = U[np.arange(len(test)), stops].mean()
    u_oracle = U[np.arange(len(test)), test.oracle_steps(w)].mean()
    u_fixed = U.mean(axis=0).max()  # the best single stop step, fitted on the test runs
    assert (u - u_fixed) / (u_oracle - u_fixed) > 0.8
