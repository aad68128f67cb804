"""`metareason bench policies`: transition-model estimation, value iteration, decision latency."""
from __future__ import annotations

import time

import numpy as np

from metareason_ros.cli.common import emit_json


def add_parser(bsub) -> None:
    p = bsub.add_parser(
        "policies", help="estimate_s per feature set, value_iteration_s, decide_us_p99",
        description="On synthetic profiles (policies/synthetic.py; 4,500 profiles, Q = 30, "
                    "T = 200 unless --quick): estimate_s per feature set (counting with "
                    "Laplace smoothing), value_iteration_s for the full feature set, and the "
                    "per-step decide() latency (p50, p99 in microseconds) of every policy.")
    p.add_argument("--quick", action="store_true", help="900 profiles, fewer decisions")
    p.add_argument("--json", action="store_true", help="print JSON only (the default output)")
    p.add_argument("--out", default=None, help="also write the JSON to this file")
    p.set_defaults(func=run)


def _train_all(data, ws):
    """Every policy, trained small and fast: the latency of decide() does not depend on how
    well a network was trained, only on its size (kept at the defaults)."""
    from metareason_ros.offline.training.policy_training import train_method

    small = {"mlp": dict(epochs=1, rows_per_epoch=5000), "rnn": dict(epochs=1),
             "dos": dict(epochs=1, min_steps=2, eval_every=2)}
    from metareason_ros.core.policies.registry import METHODS

    out = {}
    sub = data.subset(np.arange(min(len(data), 300)))
    for m in METHODS:
        out[m], _ = train_method(m, sub, ws, **small.get(m, {}))
    return out


def run(args) -> int:
    from metareason_ros.core.policies.model_based import FEATURE_SETS, TransitionModel
    from metareason_ros.offline.training.synthetic_profiles import synthetic_profiles
    from metareason_ros.cli.bench import machine_info

    t_start = time.monotonic()
    n_ws = 90 if args.quick else 450
    data = synthetic_profiles(n_ws, 10, steps=200, seed=0, levels=30)
    out = {"bench": "policies", "quick": args.quick, "profiles": len(data), "levels": 30,
           "steps": 200, "machine": machine_info()}
    est = {}
    models = {}
    for name, feats in FEATURE_SETS.items():
        best = np.inf
        for _ in range(2):
            t0 = time.perf_counter()
            m = TransitionModel.estimate(data.levels_seen, feats, data.steps, data.levels)
            best = min(best, time.perf_counter() - t0)
        est[name] = round(best, 4)
        models[name] = m
    out["estimate_s"] = est
    full = "t,q,q_prev,slope,flatness"
    vi = {}
    for name in ("t,q,q_prev", "t,q,slope,flatness", full):
        best = np.inf
        for _ in range(2):
            t0 = time.perf_counter()
            models[name].value_iteration(0.6, 0.01)
            best = min(best, time.perf_counter() - t0)
        vi[name] = round(best, 4)
    out["value_iteration_s"] = vi[full]
    out["value_iteration_s_by_features"] = vi
    pols = _train_all(data, (0.8, 0.6, 0.4, 0.2))
    from metareason_ros.core.policies.model_based import ModelBasedPolicy

    pols["model_based_full"] = ModelBasedPolicy(models[full], [0.6], [0.01])
    p50, p99 = {}, {}
    n_episodes = 5 if args.quick else 20
    for name, pol in pols.items():
        lat = []
        for k in range(n_episodes):
            ctx = data.contexts(0.6)[k]
            row = data.costs[k]
            pol.reset(ctx)
            for i in range(len(row)):
                t0 = time.perf_counter()
                pol.decide(i, float(row[i]))
                lat.append(time.perf_counter() - t0)
        lat = np.asarray(lat) * 1e6
        p50[name] = round(float(np.percentile(lat, 50)), 2)
        p99[name] = round(float(np.percentile(lat, 99)), 2)
    out["decide_us_p50"] = p50
    out["decide_us_p99"] = p99
    out["targets"] = {"estimate_s_full_max": 10.0, "value_iteration_s_max": 2.0,
                      "decide_us_p99_max": 1000.0}
    out["targets_met"] = bool(est[full] <= 10.0 and out["value_iteration_s"] <= 2.0
                              and max(p99.values()) <= 1000.0)
    out["bench_seconds"] = round(time.monotonic() - t_start, 1)
    emit_json(out, args.out)
    return 0
