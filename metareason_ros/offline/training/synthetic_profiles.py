"""Synthetic performance profiles with homotopy jumps, for tests and benchmarks.

Each workspace has a reference optimum, a detour whose best path is ``detour`` times longer, a
per-step hazard of finding the short homotopy class and a chance that the first solution is
already in it. A run starts in one class, refines it by occasional step-like improvements (ever
rarer), and, from the detour, may jump to the short class at a geometric random step. Costs are
raw path lengths, as a planner reports them.
"""
from __future__ import annotations

import numpy as np

from metareason_ros.offline.training.profilesets import ProfileSet


def synthetic_profiles(n_workspaces: int = 40, runs: int = 10, steps: int = 200, seed: int = 0,
                       levels: int = 30, hazard_scale: float = 1.0) -> ProfileSet:
    rng = np.random.default_rng(seed)
    N = n_workspaces * runs
    T = steps
    ws = np.repeat(np.arange(n_workspaces), runs)
    opt_w = rng.uniform(300.0, 600.0, n_workspaces)
    detour_w = rng.uniform(1.4, 2.2, n_workspaces)
    hazard_w = np.exp(rng.normal(np.log(1 / 60), 0.9, n_workspaces)) * hazard_scale
    p_short_w = rng.uniform(0.0, 0.3, n_workspaces)
    opt, detour, hazard = opt_w[ws], detour_w[ws], np.minimum(hazard_w[ws], 0.5)
    short_first = rng.random(N) < p_short_w[ws]
    floor_long = opt * detour
    c0 = np.where(short_first, opt * rng.uniform(1.05, 1.35, N),
                  floor_long * rng.uniform(1.0, 1.25, N))
    jump = np.where(short_first, T + 1, rng.geometric(hazard))
    after = opt * rng.uniform(1.03, 1.3, N)
    # Refinement events: rarer as time goes on, each removing part of the excess over the floor.
    i = np.arange(T + 1)
    rate = 0.35 / (1.0 + i / 15.0)
    events = rng.random((N, T + 1)) < rate[None, :]
    events[:, 0] = False
    shrink = np.where(events, rng.uniform(0.3, 0.9, (N, T + 1)), 1.0)
    costs = np.empty((N, T + 1))
    c = c0.copy()
    floor = np.where(short_first, opt, floor_long)
    for k in range(T + 1):
        jumped = jump == k
        c = np.where(jumped, np.minimum(c, after), c)
        floor = np.where(jumped, opt, floor)
        c = floor + (c - floor) * shrink[:, k]
        costs[:, k] = c
    costs = np.minimum.accumulate(costs, axis=1)
    return ProfileSet(costs, opt, opt, ws, "synthetic", levels, 2.0,
                      {"generator": "synthetic_profiles", "n_workspaces": n_workspaces,
                       "runs": runs, "steps": steps, "seed": seed})
