"""Stopping policies on profiles with known answers: oracle, features, counting, value iteration,
and the per-step path against the batched one."""
import math

import numpy as np
import pytest

from metareason_ros.core.policies.base import EpisodeContext, HistoryTracker, quality_level
from metareason_ros.offline.training.profilesets import ProfileSet
from metareason_ros.core.policies.model_based import (ModelBasedPolicy, TransitionModel,
                                                      replay_stop_table)
from metareason_ros.core.policies.simple import (BestFixedTimePolicy, CostConvergencePolicy,
                                                 FixedQualityPolicy, FixedTimePolicy,
                                                 OraclePolicy)
from metareason_ros.offline.training.synthetic_profiles import synthetic_profiles
from metareason_ros.core.planning.profile import features, quality


def _set_from_levels(levels, Q=10):
    """A ProfileSet whose true and seen levels are exactly ``levels`` (worst 100, optimum 0)."""
    lv = np.asarray(levels, dtype=float)
    costs = 100.0 - lv * (100.0 / Q) + 1e-9  # floors back to the same level
    costs[:, 0] = 100.0
    return ProfileSet(costs, 0.0, 0.0, np.arange(len(lv)), "test", Q, 1.0)


def test_oracle_stops_at_best_utility_step():
    lv = np.array([[0, 0, 5, 5, 5, 9, 9, 10, 10, 10, 10],
                   [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1]])
    data = _set_from_levels(lv)
    assert np.array_equal(data.levels_seen, lv)
    for w in (0.9, 0.5, 0.1):
        t = np.arange(11) / 10
        want = [int(np.argmax(w * row / 10 - (1 - w) * t)) for row in lv]
        ctx = data.contexts(w)
        got = OraclePolicy().stop_steps(data.costs, ctx, levels_true=lv)
        assert got.tolist() == want
        for row, c, s in zip(lv, ctx, want):  # the per-step path, primed with the profile
            o = OraclePolicy()
            o.prime(row)
            assert o.run_episode(data.costs[0], c) == s
    # hand-checked: w = 0.9 on row 0: U = 0.9 q - 0.1 t, best at step 7 (q = 1.0): 0.83
    assert OraclePolicy().stop_steps(data.costs, data.contexts(0.9), lv)[0] == 7
    # w = 0.1: time dominates, stop at once
    assert OraclePolicy().stop_steps(data.costs, data.contexts(0.1), lv).tolist() == [0, 0]


def test_quality_level_matches_vectorised_quality():
    rng = np.random.default_rng(0)
    costs = np.sort(rng.uniform(50, 100, (20, 30)), axis=1)[:, ::-1]
    worst, opt = costs[:, 0], np.full(20, 45.0)
    q = quality(costs, worst, opt, 30)
    for n in range(20):
        for i in range(30):
            assert quality_level(costs[n, i], worst[n], opt[n], 30) == round(q[n, i] * 30)


def test_features_match_hand_computed_values():
    Q, T = 10, 7
    lv = [0, 0, 3, 3, 3, 5, 5, 5]
    f = features(np.array(lv, dtype=float) / Q)
    assert np.allclose(f["q_prev"] * Q, [0, 0, 0, 3, 3, 3, 5, 5])
    assert f["flatness"].tolist() == [0, 1, 0, 1, 2, 0, 1, 2]
    assert np.allclose(f["slope"], [0, 0, 0.3 * T, 0, 0, 0.2 * T, 0, 0])
    assert np.allclose(f["t"], np.arange(8) / 7)
    ctx = EpisodeContext(0.5, predicted_optimum=0.0, first_cost=100.0, steps=T, levels=Q)
    h = HistoryTracker(ctx)
    impr = [0, 0, 1, 1, 1, 2, 2, 2]
    for i, level in enumerate(lv):
        h.update(i, 100.0 - 10.0 * level)
        assert (h.level, h.prev_level, h.flatness, h.improvements) == \
            (level, f["q_prev"][i] * Q, f["flatness"][i], impr[i])
        assert math.isclose(h.jump / Q * T, f["slope"][i])


def test_laplace_counting_gives_expected_probabilities():
    Q, T = 4, 3
    # transitions at step 0 from level 0: to 0, 1, 1, 3 (four profiles)
    lv = np.array([[0, 0, 0, 0], [0, 1, 1, 1], [0, 1, 2, 2], [0, 3, 3, 4]])
    m = TransitionModel.estimate(lv, ("t", "q"), T, Q)
    key0 = m.key_of(0, 0, 0, 0)
    for alpha in (0.0, 0.5, 1.0):
        th = m.probabilities(np.array([key0]), np.array([0]), alpha)[0]
        want = (np.array([1, 2, 0, 1, 0]) + alpha) / (4 + 5 * alpha)
        assert np.allclose(th, want)
    # step 1 from level 1 (two profiles: to 1 and to 2); support is levels >= 1 only
    th = m.probabilities(np.array([m.key_of(1, 1, 1, 0)]), np.array([1]), 1.0)[0]
    assert np.allclose(th, [0, 2 / 6, 2 / 6, 1 / 6, 1 / 6])
    # a combination never seen: uniform over the allowed levels, whatever alpha
    th = m.probabilities(np.array([m.key_of(0, 2, 0, 0)]), np.array([2]), 0.01)[0]
    assert np.allclose(th, [0, 0, 1 / 3, 1 / 3, 1 / 3])
    # no features: one distribution over all next levels (12 transitions)
    m0 = TransitionModel.estimate(lv, (), T, Q)
    th = m0.probabilities(np.array([0]), np.array([0]), 0.0)[0]
    nxt = lv[:, 1:].ravel()
    assert np.allclose(th, np.bincount(nxt, minlength=5) / 12)
    # held-out NLL (the paper's equation): sum of -log theta of the observed next levels
    nll = m.nll(lv, 1.0)
    assert nll["transitions"] == 12
    assert nll["nll_sum"] > 0 and math.isclose(nll["nll_mean"], nll["nll_sum"] / 12)


def _known_model(Q, T, p_up):
    """Counts from which theta (alpha = 0) is exactly: from level q < Q, to Q with p_up, else
    stay; features (t, q)."""
    m = TransitionModel(("t", "q"), T, Q, [], [], [], [])
    keys, rows, cols, vals = [], [], [], []
    for i in range(T):
        for q in range(Q + 1):
            keys.append(m.key_of(i, q, 0, 0))
    keys = np.array(sorted(set(int(k) for k in keys)))
    for r, k in enumerate(keys):
        q = int(k % (Q + 1))
        if q == Q:
            rows.append(r), cols.append(Q), vals.append(1000)
        else:
            rows.append(r), cols.append(Q), vals.append(int(round(1000 * p_up)))
            rows.append(r), cols.append(q), vals.append(int(round(1000 * (1 - p_up))))
    return TransitionModel(("t", "q"), T, Q, keys, rows, cols, vals)


def test_value_iteration_matches_exact_optimal_stopping_value():
    Q, T, p, w = 5, 20, 0.15, 0.7
    m = _known_model(Q, T, p)
    stop, V = m.value_iteration(w, 0.0)
    c = (1 - w) / T
    # exact, by hand: at level Q stop at once; at level 0 at step i, continuing is worth
    # p (w - c (i + 1)) + (1 - p) V_{i+1}(0); V_T(0) = -c T.
    v = -c * T
    exact_stop = [True] * (T + 1)
    for i in range(T - 1, -1, -1):
        cont = p * (w - c * (i + 1)) + (1 - p) * v
        exact_stop[i] = -c * i >= cont
        v = max(-c * i, cont)
    assert math.isclose(V[0, 0], v, rel_tol=1e-9, abs_tol=1e-12)
    assert stop[:, 0, 0].tolist() == exact_stop
    assert stop[:, Q, 0].all()
    # the policy that follows the table earns V_0 in expectation (Monte Carlo, 4 sigma)
    rng = np.random.default_rng(0)
    n = 20000
    jump = rng.geometric(p, n)  # first step at level Q
    lv = np.where(np.arange(T + 1)[None, :] >= jump[:, None], Q, 0)
    s = replay_stop_table(stop, lv, m)
    u = w * lv[np.arange(n), s] / Q - (1 - w) * s / T
    assert abs(u.mean() - v) < 4 * u.std() / math.sqrt(n)


def test_value_iteration_batched_matches_single_and_brute_force():
    data = synthetic_profiles(8, 5, steps=30, seed=3, levels=6)
    for feats in (("t", "q"), ("t", "q", "q_prev"), ("t", "q", "slope", "flatness"),
                  ("t", "slope", "flatness"), ()):
        m = TransitionModel.estimate(data.levels_seen, feats, data.steps, data.levels)
        many, Vm = m.value_iteration_many([0.3, 0.8], [0.01, 1.0])
        for ia, a in enumerate((0.01, 1.0)):
            for iw, w in enumerate((0.3, 0.8)):
                s1, V1 = m.value_iteration(w, a)
                assert np.array_equal(many[ia, iw], s1) and np.allclose(Vm[ia, iw], V1)
        # brute force on the history tree of one start state, with probabilities() per node;
        # alpha = 0 from a start never seen (profiles start at q = 0): unseen states fall back
        # to the uniform over the allowed levels
        for a, q0 in ((0.1, 0), (0.0, 2)):
            _, V = m.value_iteration(0.8, a)
            assert math.isclose(V[q0, 0], _brute(m, 0.8, a, 0, q0, 0, 0, {}),
                                rel_tol=1e-9, abs_tol=1e-12), (feats, a, q0)


def _brute(m, w, a, i, q, jump, flat, memo):
    """Optimal value by recursion over (i, q, jump, flatness), independent of the aux layout."""
    T, Q = m.steps, m.levels
    k = (i, q, jump, min(flat, 64))
    if k in memo:
        return memo[k]
    u = w * q / Q - (1 - w) * i / T
    if i == T:
        return u
    th = m.probabilities(np.array([m.key_of(i, q, jump, flat)]), np.array([q]), a)[0]
    cont = 0.0
    for nxt in range(Q + 1):
        if th[nxt] == 0:
            continue
        if nxt > q:
            cont += th[nxt] * _brute(m, w, a, i + 1, nxt, nxt - q, 0, memo)
        else:
            cont += th[nxt] * _brute(m, w, a, i + 1, q, 0, flat + 1, memo)
    memo[k] = max(u, cont)
    return memo[k]


def _policies(train):
    return {"fixed_time": FixedTimePolicy.fit(train, [0.8, 0.4]),
            "fixed_quality": FixedQualityPolicy.fit(train, [0.8, 0.4]),
            "best_fixed_time": BestFixedTimePolicy.fit(train),
            "cost_convergence_default": CostConvergencePolicy.defaults(),
            "model_based": ModelBasedPolicy(
                TransitionModel.estimate(train.levels_seen, ("t", "q", "slope", "flatness"),
                                         train.steps, train.levels), [0.4, 0.8], [0.01, 0.1])}


def test_per_step_decisions_match_batched_stop_steps():
    from metareason_ros.core.policies.projection import ProjectionPolicy

    data = synthetic_profiles(6, 4, steps=40, seed=5)
    pols = _policies(data)
    pols["projection"] = ProjectionPolicy([0.4, 0.8], [5.0, 50.0], min_points=[3, 10])
    for name, pol in pols.items():
        for w in (0.8, 0.4):
            ctx = data.contexts(w)
            batched = pol.stop_steps(data.costs, ctx)
            loop = [pol.run_episode(c, x) for c, x in zip(data.costs, ctx)]
            assert batched.tolist() == loop, name


def test_cost_convergence_defaults_fire_at_tenth_improvement():
    costs = 100.0 - np.arange(41, dtype=float)  # improves every step
    ctx = EpisodeContext(0.5, 0.0, 100.0, steps=40, levels=30)
    assert CostConvergencePolicy.defaults().run_episode(costs, ctx) == 9
    flat = np.full(41, 100.0)
    assert CostConvergencePolicy.defaults().run_episode(flat, ctx) == 40


def test_fixed_time_is_mean_oracle_step_and_best_fixed_time_maximises_mean_utility():
    data = synthetic_profiles(10, 5, steps=50, seed=2)
    for w in (0.8, 0.3):
        ft = FixedTimePolicy.fit(data, [w])
        ft.reset(data.contexts(w)[0])
        assert ft.value == round(data.oracle_steps(w).mean())
        b = BestFixedTimePolicy.fit(data)
        b.reset(data.contexts(w)[0])
        assert b.target == int(np.argmax(data.utilities(w).mean(axis=0)))


def test_fixed_times_keep_their_share_of_the_running_time_at_another_T(tmp_path):
    from metareason_ros.core.policies.registry import load_policy, save_policy

    data = synthetic_profiles(10, 5, steps=50, seed=2)
    w = 0.8
    ctx = data.contexts(w)[0]
    other = EpisodeContext(w, ctx.predicted_optimum, ctx.first_cost, steps=200, levels=30)
    ft = FixedTimePolicy.fit(data, [w])
    ft.reset(ctx)
    at_50 = ft.value
    assert 0 < at_50 < 50
    ft.reset(other)
    assert ft.value == round(at_50 * 4)
    again, _ = load_policy(save_policy(ft, str(tmp_path / "fixed_time.npz"), {"method": "fixed_time",
                                                                          "planner": "X"}))
    again.reset(other)
    assert again.value == round(at_50 * 4)
    # files made before the step's T was stored (the shipped ones): T from the manifest's data
    import os

    shipped = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                           "models", "policies", "RRTstar", "fixed_time.npz")
    old, man = load_policy(shipped)
    assert man["data"]["steps"] == 200 and old.steps == 200
    old.reset(EpisodeContext(w, 1.0, 2.0, steps=200, levels=30))
    at_200 = old.value
    old.reset(EpisodeContext(w, 1.0, 2.0, steps=100, levels=30))
    assert at_200 > 1 and old.value == round(at_200 / 2)
    b = BestFixedTimePolicy.fit(data)
    b.reset(ctx)
    best_50 = b.target
    b.reset(other)
    assert b.target == round(best_50 * 4)


def test_fixed_quality_keeps_its_quality_at_another_Q(tmp_path):
    from metareason_ros.core.policies.registry import load_policy, save_policy

    data = synthetic_profiles(10, 5, steps=50, seed=2)  # Q = 30
    w = 0.8
    ctx = data.contexts(w)[0]
    fq = FixedQualityPolicy.fit(data, [w])
    fq.reset(ctx)
    at_30 = int(fq.value)
    assert 0 < at_30 <= 30 and fq.levels == 30
    for Q in (10, 60):  # the same quality threshold (rounded up to the next level)
        fq.reset(EpisodeContext(w, ctx.predicted_optimum, ctx.first_cost, steps=50, levels=Q))
        assert fq.value == math.ceil(at_30 * Q / 30 - 1e-9)
    # at Q = 10 it stops where q first reaches the threshold quality, as at Q = 30
    opt, first = 1.0, 2.0
    costs = np.linspace(first, opt, 51)  # q runs from 0 to 1
    fq.reset(EpisodeContext(w, opt, first, steps=50, levels=10))
    stop = next(i for i, c in enumerate(costs) if fq.decide(i, c))
    assert quality(costs[stop], first, opt) >= math.ceil(at_30 / 3 - 1e-9) / 10 - 1e-9
    assert stop < 50
    again, _ = load_policy(save_policy(fq, str(tmp_path / "fixed_quality.npz"),
                                       {"method": "fixed_quality", "planner": "X"}))
    assert again.levels == 30
    # files made before Q was stored: Q from the manifest's data
    legacy = FixedQualityPolicy(fq.ws, fq.values)  # no levels in its params
    assert legacy.params() == {}
    old, man = load_policy(save_policy(legacy, str(tmp_path / "legacy.npz"),
                                       {"method": "fixed_quality", "planner": "X",
                                        "data": {"levels": 30}}))
    assert old.levels == 30


def test_model_based_rejects_episode_of_other_shape():
    data = synthetic_profiles(4, 3, steps=20, seed=1)
    pol = _policies(data)["model_based"]
    with pytest.raises(ValueError, match="T=20"):
        pol.reset(EpisodeContext(0.5, 1.0, 2.0, steps=200, levels=30))


def test_dos_ensemble_decides_by_mean_margin_online_and_batched():
    """A K-fold DOS ensemble: per-step decisions equal the batched ones, its file arrays round
    trip, and a one-member ensemble is the single network."""
    from metareason_ros.core.policies.neural import DOS_INPUTS, DOSPolicy

    rng = np.random.default_rng(2)

    def net():
        d = len(DOS_INPUTS)
        return {"l0_w": rng.normal(size=(8, d)), "l0_b": rng.normal(size=8),
                "l1_w": rng.normal(size=(1, 8)), "l1_b": np.array([-0.5]),
                "mean": np.zeros(d), "std": np.ones(d)}

    members = [(net(), [0.4, 0.8], [0.3, -0.2]), (net(), [0.4, 0.8], [-0.1, 0.4]),
               (net(), [0.2, 0.9], [0.0, 0.0])]
    ens = DOSPolicy(None, members=members)
    again = DOSPolicy.from_arrays({}, ens.arrays())
    single = DOSPolicy(*members[0])
    data = synthetic_profiles(6, 4, steps=40, seed=9)
    stops = set()
    for w in (0.8, 0.4):
        ctx = data.contexts(w)
        batched = ens.stop_steps(data.costs, ctx)
        assert batched.tolist() == [ens.run_episode(c, x) for c, x in zip(data.costs, ctx)]
        assert again.stop_steps(data.costs, ctx).tolist() == batched.tolist()
        one = DOSPolicy.ensemble([single]).stop_steps(data.costs, ctx)
        assert one.tolist() == single.stop_steps(data.costs, ctx).tolist()
        stops |= set(batched.tolist())
    assert len(stops) > 1  # the random networks do decide differently across profiles
