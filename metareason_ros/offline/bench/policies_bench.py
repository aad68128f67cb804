"""`metareason bench policies`: transition-model estimation, value iteration, decision latency.

On synthetic profiles (training/synthetic_profiles.py; 4,500 profiles, Q = 30, T = 200, or 900
with ``quick``): the model-based policy's estimation time per feature set, its value iteration
time, and the per-step decide() latency of every policy.
"""
from __future__ import annotations

import time

import numpy as np

from metareason_ros.core.policies.model_based import (FEATURE_SETS, ModelBasedPolicy,
                                                      TransitionModel)
from metareason_ros.core.policies.registry import METHODS
from metareason_ros.offline.bench.machine import machine_info
from metareason_ros.offline.training.policy_training import train_method
from metareason_ros.offline.training.synthetic_profiles import synthetic_profiles


def _train_all(data, ws):
    """Every policy, trained small and fast: the latency of decide() does not depend on how
    well a network was trained, only on its size (kept at the defaults)."""
    small = {"mlp": dict(epochs=1, rows_per_epoch=5000), "rnn": dict(epochs=1),
             "dos": dict(epochs=1, min_steps=2, eval_every=2)}
    out = {}
    sub = data.subset(np.arange(min(len(data), 300)))
    for m in METHODS:
        out[m], _ = train_method(m, sub, ws, **small.get(m, {}))
    return out


def policies_bench(quick: bool = False) -> dict:
    """The timings as a JSON-ready dict, with the targets and whether they are met."""
    t_start = time.monotonic()
    n_ws = 90 if quick else 450
    data = synthetic_profiles(n_ws, 10, steps=200, seed=0, levels=30)
    out = {"bench": "policies", "quick": quick, "profiles": len(data), "levels": 30,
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
    pols["model_based_full"] = ModelBasedPolicy(models[full], [0.6], [0.01])
    p50, p99 = {}, {}
    n_episodes = 5 if quick else 20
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
    return out
