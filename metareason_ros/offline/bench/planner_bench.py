"""`metareason bench planner`: the planning core's speed on the two-passage benchmark problem.

In one run on two_passages seed 0: collision checks per second (trivial, state, motion, called
by OMPL from C++), and per planner the profile recorder's overhead, iterations and work units per
second and the latency from a stop request to solve() returning; beside them, where g++ and
libompl-dev are installed, the same problem's iterations per second in plain C++ OMPL
(offline/bench/native.py).
"""
from __future__ import annotations

import math
import random
import statistics
import threading
import time

import numpy as np

from metareason_ros.core.planning.planner import (PlannerSpec, PlanningContext, RunConfig,
                                                  StopHandle)
from metareason_ros.offline.bench.machine import machine_info
from metareason_ros.offline.bench.native import native_iterations_per_s
from metareason_ros.offline.generation.distributions import two_passages


def percentile(values, q):
    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else None


def planner_bench(planners, quick: bool = False, native: bool = True) -> dict:
    """The measurements as one JSON-ready dict (``quick``: small sizes, under 60 s)."""
    from metareason_ros.core.planning._ompl import ob  # lazy: pulls ompl's bindings

    t_start = time.monotonic()
    pr = two_passages(0)
    t0 = time.monotonic()
    ctx = PlanningContext(pr.workspace)
    out = {"bench": "planner", "quick": quick, "problem": "two_passages seed 0 (500 x 500 m, "
           "1 m cells, L-shaped robot)", "machine": machine_info(),
           "context_build_s": round(time.monotonic() - t0, 3)}

    # -- collision checking, called by OMPL from C++ on uniform random states
    n_states = 100_000 if quick else 400_000
    trivial_si = ob.SpaceInformation(ctx.space)
    trivial_si.setStateValidityChecker(ob.StateValidityCheckerFn(lambda s: True))
    trivial_si.setup()
    trivial_si.probabilityOfValidState(1000)
    ctx.si.probabilityOfValidState(1000)
    best_trivial = best_fast = 0.0
    for _ in range(3):  # interleaved, best of three: the machine's noise hits both alike
        t0 = time.perf_counter()
        trivial_si.probabilityOfValidState(n_states)
        best_trivial = max(best_trivial, n_states / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        ctx.si.probabilityOfValidState(n_states)
        best_fast = max(best_fast, n_states / (time.perf_counter() - t0))
    out["trivial_checks_per_s"] = round(best_trivial)
    out["state_checks_per_s"] = round(best_fast)
    out["state_checks_vs_trivial"] = round(best_fast / best_trivial, 3)

    # -- motion checks: random pairs up to RRT*'s range (100 m) apart, through OMPL
    rng = np.random.default_rng(0)
    n_motions = 20_000 if quick else 100_000
    xmin, ymin, xmax, ymax = pr.workspace.bounds
    a = np.column_stack((rng.uniform(xmin, xmax, n_motions), rng.uniform(ymin, ymax, n_motions),
                         rng.uniform(-math.pi, math.pi, n_motions)))
    d = rng.uniform(0, 100, n_motions)
    ang = rng.uniform(-math.pi, math.pi, n_motions)
    b = np.column_stack((np.clip(a[:, 0] + d * np.cos(ang), xmin, xmax - 1e-6),
                         np.clip(a[:, 1] + d * np.sin(ang), ymin, ymax - 1e-6),
                         rng.uniform(-math.pi, math.pi, n_motions)))
    sa = [ctx._state(p) for p in a]
    sb = [ctx._state(p) for p in b]
    check = ctx.si.checkMotion
    t0 = time.perf_counter()
    valid = sum(check(s1(), s2()) for s1, s2 in zip(sa, sb))
    out["motion_checks_per_s"] = round(n_motions / (time.perf_counter() - t0))
    out["motion_checks_valid_fraction"] = round(valid / n_motions, 3)

    # -- per planner: recording overhead, iterations/s, stop latency
    seconds = 1.0 if quick else 2.0
    seeds = (1, 2) if quick else (1, 2, 3)
    n_stops = 8 if quick else 30
    overhead, iters, latency50, latency99, work_rates = {}, {}, {}, {}, {}
    for name in planners:
        spec = PlannerSpec(name)
        ratios, its, rates = [], [], []
        for seed in seeds:
            rec = ctx.plan(pr.start, pr.goal, spec, RunConfig(running_time=seconds, seed=seed))
            bare = ctx.plan(pr.start, pr.goal, spec,
                            RunConfig(running_time=seconds, seed=seed, record_profile=False))
            if rec.status != "solved" or bare.status != "solved":
                continue
            ratios.append((rec.work / rec.solve_seconds) / (bare.work / bare.solve_seconds))
            rates.append(bare.work / bare.solve_seconds)
            if bare.iterations is not None:
                its.append(bare.iterations / bare.solve_seconds)
        overhead[name] = round(1.0 - statistics.median(ratios), 4) if ratios else None
        iters[name] = round(statistics.median(its), 1) if its else None
        work_rates[name] = round(statistics.median(rates)) if rates else None
        lat = []
        for k in range(n_stops):
            stop = StopHandle()
            delay = 0.05 + 0.25 * random.Random(k).random()
            timer = threading.Timer(delay, stop.stop)
            timer.start()
            res = ctx.plan(pr.start, pr.goal, spec, RunConfig(running_time=5.0, seed=100 + k),
                           stop=stop)
            timer.cancel()
            if stop.requested_at is not None and math.isfinite(res.solve_returned_at):
                lat.append((res.solve_returned_at - stop.requested_at) * 1e3)
        latency50[name] = round(percentile(lat, 50), 3) if lat else None
        latency99[name] = round(percentile(lat, 99), 3) if lat else None
    out["profile_overhead"] = overhead
    out["stop_latency_ms_p50"] = latency50
    out["stop_latency_ms_p99"] = latency99
    out["iterations_per_s"] = iters
    out["work_units_per_s"] = work_rates

    result = None
    if native:
        wanted = [p for p in ("RRTstar", "PRMstar", "LazyPRMstar") if p in planners]
        result = native_iterations_per_s(ctx.cspace, pr.start, pr.goal, planners=wanted,
                                         seconds=seconds, seeds=seeds)
    if result is not None:
        out["native_iterations_per_s"] = result["iterations_per_s"]
        out["native_ompl_version"] = result.get("ompl_version")
        out["iterations_vs_native"] = {
            k: round(iters[k] / v, 3) for k, v in result["iterations_per_s"].items()
            if iters.get(k) and v}
    else:
        out["native_iterations_per_s"] = None
    out["bench_seconds"] = round(time.monotonic() - t_start, 1)
    return out
