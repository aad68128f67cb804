"""Does sharing between k planner instances pay? OMPL's path hybridization, measured offline.

The pool (core/planning/pool.py) runs k instances of one planner with seeds ``seed + i`` and
returns the best path any of them found. OMPL's ``ompl::tools::ParallelPlan`` goes one step
further: it records every instance's solution in a ``geometric::PathHybridization`` (a graph
of the paths' states plus the motion-checked edges between states the alignment of two paths
matches) and returns the shortest path through that graph. This script measures what that
adds on the published datasets' problems, and what it costs:

- workspaces: ``--workspaces`` held-out problems (``ProfileDataset.held_out_mask``) of each
  dataset in ``--envs`` (data/published/<env>/), drawn with ``--seed``; the dataset's robot,
  start, goal and stored optimum;
- planning: the product's set-up (``PlanningContext``: the C-space map, the SE(2) space, the
  compiled checkers; the planner with ``default_params`` and the dataset's parameters, the
  path-length objective the planner makes itself, the goal tolerance of ``RunConfig``);
  ``max(--k)`` instances per (workspace, planner), instance i seeded ``base + i`` as the pool
  seeds them, so k = 2 is the first two of the k = 4 instances. Instances run one after
  another in this process and each is timed in CPU seconds (``time.process_time``): phase 1
  until the first solution (at most the dataset's phase-1 time), then ``--running-time``
  seconds of phase 2 in ``solve()`` slices that end at the checkpoints (``--checkpoints``,
  fractions of the running time after the instance's own first solution, the datasets' profile
  convention); PRM* in slices of ``planning.SLICE`` as the product runs it. A slice continues
  the planner's tree or roadmap; after each one the ProblemDefinition's solution is read and
  cleared (PRM*'s solution list is in no cost order in these bindings, see planner.py) and the
  instance's best path so far kept;
- at each checkpoint and k: the least cost of the instances' paths (what the pool returns),
  and the hybrid of the same paths (each path verified by the product's exact check first, as
  the pool only returns verified paths), with the CPU seconds of the hybridization
  (``process_time`` around preparing the inputs, ``recordPath`` of each and
  ``computeHybridPath``). Variants (``--variants``): ``parallelplan`` records the paths as
  they are with ``matchAcrossGaps = false`` (what ParallelPlan does); ``dense`` first
  interpolates each path to states at most ``--dense-step`` x the map's larger side apart
  (more crossing points; the cost is unchanged: SE(2) interpolation keeps the length; a
  segment is split only where its sub-motions pass ``si.checkMotion`` again, see ``_dense``);
  ``dense_gaps`` also matches across alignment gaps. Baseline: OMPL's PathSimplifier on the
  best instance path alone (``--simplify-time`` CPU s), and on the hybrid. The hybrid is
  checked state by state and motion by motion with the SpaceInformation, and with the
  product's exact footprint check.

What OMPL guarantees (PathHybridization.cpp, 1.7): every recorded path is a root-to-goal path
of the graph with its own motion costs, new edges are added only where ``si->checkMotion``
passes, and ``computeHybridPath`` is Dijkstra over the path-length objective: the hybrid is
valid if its inputs are, and never costs more than the best input (up to rounding).

The comparison (does it pay?): the hybrid's gain next to what 0.1 s more planning gains late
in the run: the relative improvement of the pool's best path from the 50% to the 100%
checkpoint of these same runs, per 0.1 s, and the datasets' best-of-k profiles
(``offline.studies.instances.at_instances``) in their last 0.1 s (the datasets' work clock).
``worth_s``: how many seconds of that late planning the hybrid's mean gain equals; it pays
when that is well above its CPU seconds. ``dU``: U = w q - (1 - w) t gained, q with the
pool's first cost as worst and the stored optimum, t the hybridization's CPU s / running time.

    .venv/bin/python -m metareason_ros.offline.studies.hybridization \\
        --out reports/hybridization.json
"""
from __future__ import annotations

import argparse
import datetime
import gc
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from importlib.metadata import PackageNotFoundError, version

import numpy as np

from metareason_ros.core.planning import planner as planning
from metareason_ros.core.planning.planner import (ANYTIME_PLANNERS, PlannerSpec,
                                                  PlanningContext, RunConfig, default_params)
from metareason_ros.core.planning.profile import quality
from metareason_ros.offline.generation.datasets import (GenerateSpec, dataset_robot,
                                                        derive_seed, load_dataset)
from metareason_ros.offline.studies.instances import at_instances

MODULE = "metareason_ros.offline.studies.hybridization"  # run as python -m MODULE
# the repository root (git commit, default data and report paths): three folders above this file
ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))

VARIANTS = {"parallelplan": (False, False), "dense": (True, False),
            "dense_gaps": (True, True)}  # name: (interpolate, matchAcrossGaps)
IMPROVED = 1e-3  # a hybrid "improves" when it is more than 0.1% shorter than the best input
WS = (0.8, 0.6, 0.4, 0.2)
LATE = 0.1  # seconds: the planning step the hybrid's gain is compared with


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- problems
def select_workspaces(ds, n: int, seed: int) -> list:
    """``n`` held-out workspace ids of a dataset, drawn with ``seed`` (sorted)."""
    ids = np.array(sorted(set(ds.workspace_id[ds.held_out_mask()].tolist())), dtype=np.int64)
    if n < len(ids):
        ids = np.sort(np.random.default_rng(seed).choice(ids, size=n, replace=False))
    return [int(i) for i in ids]


def make_planner(ctx: PlanningContext, spec: PlannerSpec, pdef):
    """The OMPL planner of ``spec`` on ``pdef`` with the product's parameters (default_params
    for the map, then the spec's), set up; as PlanningContext.plan makes it."""
    from metareason_ros.core.planning._ompl import og  # lazy: pulls ompl

    pl = getattr(og, spec.name)(ctx.si)
    params = pl.params()
    for key, value in {**default_params(spec.name, max(ctx.workspace.size_m),
                                          ctx.workspace.resolution),
                       **spec.params}.items():
        if not (params.hasParam(key) and params.setParam(key, str(value))):
            raise ValueError(f"{spec.name}: cannot set parameter {key!r} = {value!r}")
    pl.setProblemDefinition(pdef)
    pl.setup()
    return pl


def _seed_ompl(seed: int) -> None:
    from metareason_ros.core.planning._ompl import ou  # lazy: pulls ompl

    ou.setLogLevel(ou.LOG_NONE)  # "re-seeding will not lead to deterministic sampling"
    ou.RNG.setSeed(int(seed) & 0x7FFFFFFF or 1)
    ou.setLogLevel(ou.LOG_WARN)


# ----------------------------------------------------------------------------- one instance
def run_instance(ctx: PlanningContext, start, goal, spec: PlannerSpec, seed: int,
                 running_time: float, checkpoints, phase1_time: float = 5.0,
                 goal_tolerance: float | None = None) -> dict:
    """One planner instance on CPU time: phase 1 to the first solution, then ``running_time``
    CPU seconds in slices ending at ``checkpoints`` (fractions). Returns the best path (an
    ``og.PathGeometric`` copy, or None) and its cost at each checkpoint, the first solution's
    cost and CPU seconds, and the instance's CPU seconds in all."""
    from metareason_ros.core.planning._ompl import ob, og  # lazy: pulls ompl

    tol = RunConfig().goal_tolerance if goal_tolerance is None else goal_tolerance
    ctx.check_pose(start, "start")
    ctx.check_pose(goal, "goal")
    _seed_ompl(seed)
    pdef = ob.ProblemDefinition(ctx.si)
    pdef.setStartAndGoalStates(ctx._state(start), ctx._state(goal), tol)
    pl = make_planner(ctx, spec, pdef)
    if spec.name in ("RRTstar", "InformedRRTstar", "SORRTstar"):
        best = pl.bestCost
        found = lambda: math.isfinite(best().value())  # noqa: E731
    elif spec.name == "LazyPRMstar":
        prop = pl.getPlannerProgressProperties()["best cost REAL"]
        found = lambda: math.isfinite(float(prop()))  # noqa: E731
    else:  # PRM* (never reports its best cost mid-solve, planner.py) and the rest: slices
        found = None
    sliced = spec.name == "PRMstar"  # phase 2 in slices too, as the product runs it
    clock = time.process_time
    best_path, best_cost = None, math.inf

    def solve(until: float, first: bool) -> None:
        nonlocal best_path, best_cost
        if first and found is not None:
            fn = lambda: clock() >= until or found()  # noqa: E731
        else:
            fn = lambda: clock() >= until  # noqa: E731
        pl.solve(ob.PlannerTerminationCondition(ob.PlannerTerminationConditionFn(fn)))
        if pdef.hasExactSolution():
            p = pdef.getSolutionPath()
            if p.length() < best_cost:
                best_path, best_cost = og.PathGeometric(p), float(p.length())
        if pdef.getSolutionCount():
            pdef.clearSolutionPaths()

    t0 = clock()
    step = planning.SLICE if sliced else math.inf
    first_step = phase1_time if found is not None else planning.SLICE
    while best_path is None and clock() - t0 < phase1_time:
        solve(min(clock() + first_step, t0 + phase1_time), True)
    out = {"seed": int(seed), "planner": spec.name, "paths": {}, "costs": {},
           "first_cost": best_cost, "first_cpu_s": clock() - t0}
    if best_path is None:
        out["cpu_s"] = clock() - t0
        return out
    t_first = clock()
    for f in sorted(checkpoints):
        until = t_first + f * running_time
        while clock() < until:
            solve(min(clock() + step, until), False)
        out["paths"][f], out["costs"][f] = best_path, best_cost
    out["cpu_s"] = clock() - t0
    return out


# ----------------------------------------------------------------------------- hybridization
def _dense(si, path, step: float) -> tuple:
    """(a copy of ``path`` with states at most ``step`` apart, segments left whole). Each
    segment is split only where every one of its sub-motions passes ``si.checkMotion``: the
    product's motion check samples a footprint grown by a margin at fixed fractions of a
    motion, so a sub-motion of a checked motion may fail it (its samples fall elsewhere; the
    exact check still passes), and an unchecked edge would void the hybrid's validity."""
    from metareason_ros.core.planning._ompl import ob, og  # lazy: pulls ompl

    space = si.getStateSpace()
    out = og.PathGeometric(si)
    out.append(path.getState(0))
    whole = 0
    for i in range(path.getStateCount() - 1):
        a, b = path.getState(i), path.getState(i + 1)
        m = int(math.ceil(si.distance(a, b) / step))
        if m > 1:
            mid = [ob.State(space) for _ in range(m - 1)]
            for j, s in enumerate(mid, 1):
                space.interpolate(a, b, j / m, s())
            chain = [a, *(s() for s in mid), b]
            if all(si.checkMotion(chain[j], chain[j + 1]) for j in range(m)):
                for s in mid:
                    out.append(s())
            else:
                whole += 1
        out.append(b)
    return out, whole


def hybridize(si, paths, dense_step: float = 0.0, match_across_gaps: bool = False) -> dict:
    """The hybrid of ``paths`` (og.PathGeometric of ``si``): its path (a copy), cost (length),
    the CPU seconds of preparing and recording the inputs and computing it, the connection
    attempts OMPL reports, and (dense) how many segments had to stay whole (``_dense``)."""
    from metareason_ros.core.planning._ompl import og, ou  # lazy: pulls ompl

    clock = time.process_time
    t0 = clock()
    whole = 0
    if dense_step > 0:
        inputs = []
        for p in paths:
            q, n = _dense(si, p, dense_step)
            inputs.append(q)
            whole += n
    else:
        inputs = [og.PathGeometric(p) for p in paths]
    h = og.PathHybridization(si)
    attempts = 0
    for p in inputs:
        attempts += int(h.recordPath(p, bool(match_across_gaps)))
    ou.setLogLevel(ou.LOG_ERROR)  # "No path to goal was found" is answered below
    h.computeHybridPath()
    ou.setLogLevel(ou.LOG_WARN)
    hp = h.getHybridPath()
    cpu = clock() - t0
    if hp is None or hp.getStateCount() == 0:
        return {"path": None, "cost": math.inf, "cpu_s": cpu, "attempts": attempts,
                "unsplit": whole}
    hp = og.PathGeometric(hp)
    return {"path": hp, "cost": float(hp.length()), "cpu_s": cpu, "attempts": attempts,
            "unsplit": whole}


def simplify(si, path, budget: float) -> dict:
    """OMPL's own post-processing of one path (what SimpleSetup's simplifySolution runs:
    ``PathSimplifier.simplify``), on a copy, for at most ``budget`` CPU seconds: the baseline
    that needs no second path. Its steps (vertex removal, shortcuts, B-spline averaging of
    corners, each kept only where the motions check) do not lengthen a path."""
    from metareason_ros.core.planning._ompl import ob, og  # lazy: pulls ompl

    clock = time.process_time
    t0 = clock()
    q = og.PathGeometric(path)
    ptc = ob.PlannerTerminationCondition(ob.PlannerTerminationConditionFn(
        lambda: clock() - t0 >= budget))
    og.PathSimplifier(si).simplify(q, ptc)
    return {"path": q, "cost": float(q.length()), "cpu_s": clock() - t0}


def poses(path) -> np.ndarray:
    return np.array([(path.getState(i).getX(), path.getState(i).getY(),
                      path.getState(i).getYaw()) for i in range(path.getStateCount())], float)


def si_valid(si, path) -> bool:
    """Every state valid and every motion passes ``si.checkMotion``."""
    n = path.getStateCount()
    if n == 0 or not all(si.isValid(path.getState(i)) for i in range(n)):
        return False
    return all(si.checkMotion(path.getState(i), path.getState(i + 1)) for i in range(n - 1))


# ----------------------------------------------------------------------------- one workspace
def study_workspace(ctx: PlanningContext, start, goal, planner: str, ks=(2, 4),
                    running_time: float = 1.0, checkpoints=(0.25, 0.5, 1.0), base_seed: int = 1,
                    variants=tuple(VARIANTS), dense_step: float = 0.02, optimum: float = math.nan,
                    params: dict | None = None, phase1_time: float = 5.0,
                    simplify_time: float = 0.05, keep_paths: bool = False,
                    log=None, label: str = "") -> tuple:
    """(cases, instances) of one (workspace, planner): ``max(ks)`` instances seeded
    ``base_seed + i``; a case per (k, checkpoint, variant) with the pool's least cost, the
    hybrid's, the hybridization's CPU seconds and the checks. ``keep_paths``: the cases keep
    the hybrid (``og.PathGeometric``) and its inputs under ``"_hybrid"`` / ``"_inputs"``."""
    spec = PlannerSpec(planner, params or {})
    checkpoints = tuple(sorted(float(f) for f in checkpoints))
    step = float(dense_step) * max(ctx.workspace.size_m)
    insts = []
    for i in range(max(ks)):
        inst = run_instance(ctx, start, goal, spec, base_seed + i, running_time, checkpoints,
                            phase1_time)
        # the pool returns only paths that pass the product's exact check
        inst["verified"] = {f: bool(ctx.cspace.path_free(poses(p)))
                            for f, p in inst["paths"].items()}
        insts.append(inst)
        if log:
            c = [f"{inst['costs'][f]:.1f}" for f in checkpoints if f in inst["costs"]]
            log(f"{label} {planner} instance {i + 1}/{max(ks)} seed {inst['seed']}: first "
                f"{inst['first_cost']:.1f} after {inst['first_cpu_s']:.2f} s, "
                f"{' -> '.join(c) or 'no solution'} ({inst['cpu_s']:.2f} CPU s)")
    cases = []
    for k in ks:
        members = insts[:k]
        firsts = [m for m in members if math.isfinite(m["first_cost"])]
        worst = min(firsts, key=lambda m: m["first_cpu_s"])["first_cost"] if firsts else math.nan
        for f in checkpoints:
            paths = [m["paths"][f] for m in members if f in m["paths"] and m["verified"][f]]
            if not paths:
                continue
            costs = [float(p.length()) for p in paths]
            best = min(costs)
            simp = simplify(ctx.si, paths[int(np.argmin(costs))], simplify_time) \
                if simplify_time > 0 else None
            for name in variants:
                dense, gaps = VARIANTS[name]
                hyb = hybridize(ctx.si, paths, step if dense else 0.0, gaps)
                ok_si = hyb["path"] is not None and si_valid(ctx.si, hyb["path"])
                ok_exact = hyb["path"] is not None and \
                    bool(ctx.cspace.path_free(poses(hyb["path"])))
                hc = hyb["cost"]
                q = quality(np.array([best, hc]), worst, optimum, levels=None) \
                    if math.isfinite(optimum) and math.isfinite(worst) else [math.nan] * 2
                case = {"planner": planner, "k": k, "checkpoint": f, "variant": name,
                        "inputs": len(paths), "instance_costs": costs, "min_cost": best,
                        "hybrid_cost": hc, "rel_improvement": 1.0 - hc / best,
                        "hybrid_cpu_s": hyb["cpu_s"], "attempts": hyb["attempts"],
                        "unsplit_segments": hyb["unsplit"],
                        "hybrid_states": 0 if hyb["path"] is None else
                        hyb["path"].getStateCount(),
                        "valid_si": bool(ok_si), "valid_exact": bool(ok_exact),
                        "worst": worst, "optimum": optimum,
                        "dq": float(q[1] - q[0]), "seeds": [m["seed"] for m in members]}
                if simp is not None:
                    hs = simplify(ctx.si, hyb["path"], simplify_time) if hyb["path"] is not None \
                        else {"path": None, "cost": math.inf, "cpu_s": 0.0}
                    case.update(
                        simplified_min_cost=simp["cost"], simplify_cpu_s=simp["cpu_s"],
                        simplified_valid_si=bool(si_valid(ctx.si, simp["path"])),
                        simplified_valid_exact=bool(ctx.cspace.path_free(poses(simp["path"]))),
                        hybrid_simplified_cost=hs["cost"], hybrid_simplify_cpu_s=hs["cpu_s"],
                        hybrid_simplified_valid_si=hs["path"] is not None and
                        bool(si_valid(ctx.si, hs["path"])))
                if keep_paths:
                    case["_hybrid"], case["_inputs"] = hyb["path"], paths
                cases.append(case)
    return cases, [{k: v for k, v in m.items() if k != "paths"} for m in insts]


# ----------------------------------------------------------------------------- summaries
def _stats(x) -> dict:
    x = np.asarray(x, float)
    if not len(x):
        return {"mean": math.nan, "p95": math.nan, "max": math.nan}
    return {"mean": float(np.mean(x)), "p95": float(np.percentile(x, 95)),
            "max": float(np.max(x))}


def late_gain(cases, k: int, planner: str, running_time: float, a: float = 0.5,
              b: float = 1.0) -> float:
    """Mean relative improvement of the pool's best cost per ``LATE`` s between checkpoints
    ``a`` and ``b`` of these runs (one value per workspace: the first variant's cases)."""
    first = cases[0]["variant"] if cases else None
    by_ws: dict = {}
    for c in cases:
        if c["planner"] == planner and c["k"] == k and c["variant"] == first:
            key = (c.get("env", ""), c.get("workspace", 0))
            by_ws.setdefault(key, {})[c["checkpoint"]] = c["min_cost"]
    g = [(v[a] - v[b]) / v[a] for v in by_ws.values() if a in v and b in v]
    if not g:
        return math.nan
    return float(np.mean(g)) * LATE / ((b - a) * running_time)


def summarise(cases, running_time: float, ws=WS, dataset_gain: dict | None = None) -> dict:
    """{planner: {k: {variant: {checkpoint: figures}}}} and, per planner and k, the headline
    at the last checkpoint (see the module docstring for worth_s and dU)."""
    out: dict = {}
    keys = sorted({(c["planner"], c["k"], c["variant"], c["checkpoint"]) for c in cases},
                  key=lambda t: (t[0], t[1], list(VARIANTS).index(t[2]), t[3]))
    for planner, k, variant, f in keys:
        sel = [c for c in cases if (c["planner"], c["k"], c["variant"], c["checkpoint"]) ==
               (planner, k, variant, f)]
        rel = np.array([c["rel_improvement"] for c in sel])
        cpu = [c["hybrid_cpu_s"] for c in sel]
        dq = np.array([c["dq"] for c in sel])
        row = {"cases": len(sel), "mean_rel_improvement": float(np.mean(rel)),
               "median_rel_improvement": float(np.median(rel)),
               "max_rel_improvement": float(np.max(rel)),
               "share_improved": float(np.mean(rel > IMPROVED)),
               "share_worse": float(np.mean([c["hybrid_cost"] > c["min_cost"] * (1 + 1e-9)
                                             for c in sel])),
               "hybrid_cpu_s": _stats(cpu),
               "mean_attempts": float(np.mean([c["attempts"] for c in sel])),
               "share_valid_si": float(np.mean([c["valid_si"] for c in sel])),
               "share_valid_exact": float(np.mean([c["valid_exact"] for c in sel])),
               "mean_dq": float(np.nanmean(dq)) if np.isfinite(dq).any() else math.nan,
               "dU": {f"{w:g}": float(np.nanmean(w * dq - (1 - w) * np.array(cpu) /
                                                 running_time))
                      if np.isfinite(dq).any() else math.nan for w in ws}}
        if all("simplified_min_cost" in c for c in sel):
            sm = np.array([c["simplified_min_cost"] for c in sel])
            hs = np.array([c["hybrid_simplified_cost"] for c in sel])
            mins = np.array([c["min_cost"] for c in sel])
            row["simplify"] = {
                "best_simplified_rel_improvement": float(np.mean(1 - sm / mins)),
                "hybrid_simplified_rel_improvement": float(np.mean(1 - hs / mins)),
                "hybrid_simplified_over_best_simplified": float(np.mean(1 - hs / sm)),
                "share_hybrid_simplified_better": float(np.mean(hs < sm * (1 - IMPROVED))),
                "simplify_cpu_s": _stats([c["simplify_cpu_s"] for c in sel]),
                "share_valid_si": float(np.mean([c["simplified_valid_si"] and
                                                 c["hybrid_simplified_valid_si"]
                                                 for c in sel])),
                "share_best_simplified_valid_exact": float(np.mean(
                    [c["simplified_valid_exact"] for c in sel]))}
        out.setdefault(planner, {}).setdefault(str(k), {}).setdefault(variant, {})[f"{f:g}"] = row
    headline: dict = {}
    for planner, by_k in out.items():
        for k, by_v in by_k.items():
            gain = late_gain(cases, int(k), planner, running_time)
            dgain = (dataset_gain or {}).get(planner, {}).get(k, {}).get("0.9-1", math.nan)
            for variant, by_f in by_v.items():
                last = by_f[max(by_f, key=float)]
                m = last["mean_rel_improvement"]
                headline.setdefault(planner, {}).setdefault(k, {})[variant] = {
                    "mean_rel_improvement": m, "share_improved": last["share_improved"],
                    "hybrid_cpu_s_mean": last["hybrid_cpu_s"]["mean"],
                    "hybrid_cpu_s_p95": last["hybrid_cpu_s"]["p95"],
                    "late_planning_gain_per_0.1s": gain,
                    "dataset_gain_per_0.1s_at_0.9_1": dgain,
                    "worth_s": m / gain * LATE if gain > 0 else math.nan,
                    "worth_s_dataset": m / dgain * LATE if dgain > 0 else math.nan,
                    "dU": last["dU"]}
                if "simplify" in last:
                    sm = last["simplify"]
                    headline[planner][k][variant].update(
                        best_simplified_rel_improvement=sm["best_simplified_rel_improvement"],
                        hybrid_simplified_rel_improvement=sm[
                            "hybrid_simplified_rel_improvement"],
                        hybrid_simplified_over_best_simplified=sm[
                            "hybrid_simplified_over_best_simplified"],
                        simplify_cpu_s_mean=sm["simplify_cpu_s"]["mean"])
    return {"by_checkpoint": out, "headline": headline}


def dataset_gains(ds, planners, ks, windows=((0.15, 0.25), (0.4, 0.5), (0.9, 1.0))) -> dict:
    """{planner: {k: {"a-b": mean relative improvement of the best-of-k profile from a to b
    seconds}}} from a dataset's profiles (every workspace; k = 1: the runs themselves)."""
    out: dict = {}
    dt = ds.running_time / ds.steps
    for p in planners:
        sub = ds.subset(ds.planner == p)
        for k in ks:
            prof = sub if k == 1 else at_instances(sub, k)[0]
            row = {}
            for a, b in windows:
                ia, ib = int(round(a / dt)), int(round(b / dt))
                ca, cb = prof.costs[:, ia], prof.costs[:, ib]
                okr = np.isfinite(ca) & np.isfinite(cb) & (ca > 0)
                row[f"{a:g}-{b:g}"] = float(np.mean((ca[okr] - cb[okr]) / ca[okr]))
            row["profiles"] = int(len(prof.costs))
            out.setdefault(p, {})[str(k)] = row
    return out


def _pool_gains(per_env: dict) -> dict:
    """Mean over environments of dataset_gains (each environment weighted alike)."""
    out: dict = {}
    for env in per_env.values():
        for p, by_k in env.items():
            for k, row in by_k.items():
                for key, v in row.items():
                    if key != "profiles":
                        out.setdefault(p, {}).setdefault(k, {}).setdefault(key, []).append(v)
    return {p: {k: {key: float(np.mean(v)) for key, v in row.items()} for k, row in by_k.items()}
            for p, by_k in out.items()}


def _clean(o):
    """JSON-ready: numpy scalars as numbers, NaN / inf as null."""
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items() if not str(k).startswith("_")}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def machine() -> dict:
    try:
        ompl_version = version("ompl")
    except PackageNotFoundError:
        ompl_version = ""
    try:
        commit = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10).stdout.strip()
    except OSError:
        commit = ""
    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpu_count": os.cpu_count(), "loadavg_at_start": list(os.getloadavg()),
            "ompl": ompl_version, "git_commit": commit}


# ----------------------------------------------------------------------------- driver
def run_study(args) -> dict:
    t_cpu, t_wall = time.process_time(), time.monotonic()
    started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    meta = {"command": " ".join(shlex.quote(a) for a in getattr(args, "argv", sys.argv)),
            "python": sys.executable,
            "date": started, "machine": machine(), "args": vars(args).copy(),
            "clock": "CPU seconds of this process (time.process_time) per instance; the "
                     "datasets' profiles are on their work clock"}
    meta["args"].pop("argv", None)
    cases, instances, gains, workspaces = [], [], {}, []
    n_total = len(args.envs) * args.workspaces * len(args.planners)
    done = 0
    for env in args.envs:
        path = os.path.join(args.data, env)
        ds = load_dataset(path)
        spec = GenerateSpec.from_dict(ds.spec["spec"])
        robot = dataset_robot(ds)
        gains[env] = dataset_gains(ds, args.planners, sorted({1, *args.k}))
        for wid in select_workspaces(ds, args.workspaces, args.seed):
            w = ds.workspaces[wid]
            t0 = time.process_time()
            ctx = PlanningContext(ds.workspace(wid), robot)
            opt = float(w.get("best_known_optimum", w["reference_optimum"]))
            workspaces.append({"env": env, "workspace_id": wid, "optimum": opt,
                               "start": list(w["start"]), "goal": list(w["goal"]),
                               "build_cpu_s": time.process_time() - t0})
            for planner in args.planners:
                done += 1
                label = f"[{done}/{n_total}] {env} ws {wid}"
                base = derive_seed(args.seed, wid, ANYTIME_PLANNERS.index(planner))
                c, insts = study_workspace(
                    ctx, w["start"], w["goal"], planner, args.k, args.running_time,
                    args.checkpoints, base, args.variants, args.dense_step, opt, spec.params,
                    spec.phase1_time, args.simplify_time, log=_log, label=label)
                for x in c + insts:
                    x.update(env=env, workspace=wid)
                cases += c
                instances += insts
                last = [x for x in c if x["checkpoint"] == max(args.checkpoints)]
                _log(f"{label} {planner}: " + ", ".join(
                    f"k={x['k']} {x['variant']}: {x['min_cost']:.1f} -> {x['hybrid_cost']:.1f} "
                    f"({100 * x['rel_improvement']:.2f}%, {1e3 * x['hybrid_cpu_s']:.1f} ms)"
                    for x in last))
            del ctx
            gc.collect()
    meta.update(cpu_s=time.process_time() - t_cpu, wall_s=time.monotonic() - t_wall)
    return build_report(meta, cases, instances, gains, workspaces, args.running_time)


def build_report(meta: dict, cases: list, instances: list, gains: dict, workspaces: list,
                 running_time: float) -> dict:
    """The JSON report: headline and per-checkpoint figures (``summarise``), the datasets'
    planning gains (``gains``: {env: dataset_gains(...)}), and every workspace, instance and
    case (NaN and inf written as null)."""
    dgain = _pool_gains(gains)
    summary = summarise(cases, running_time, dataset_gain=dgain)
    return _clean({"meta": meta, "headline": summary["headline"],
                   "by_checkpoint": summary["by_checkpoint"],
                   "dataset_gain_per_window": {"per_env": gains, "mean": dgain},
                   "workspaces": workspaces, "instances": instances, "cases": cases})


def dumps(report: dict) -> str:
    """The report as JSON: indented, one line per instance and per case."""
    rows = ("instances", "cases")
    head = json.dumps({k: v for k, v in report.items() if k not in rows}, indent=1,
                      allow_nan=False)
    parts = [head[:-2]]  # without the closing "\n}"
    for key in rows:
        if key in report:
            lines = ",\n  ".join(json.dumps(r, allow_nan=False) for r in report[key])
            parts.append(f',\n "{key}": [\n  {lines}\n ]')
    return "".join(parts) + "\n}\n"


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "data", "published"))
    ap.add_argument("--envs", nargs="+", default=["two_passages", "forest", "rooms"])
    ap.add_argument("--workspaces", type=int, default=6, help="held-out workspaces per env")
    ap.add_argument("--planners", nargs="+", default=["RRTstar", "PRMstar", "LazyPRMstar"])
    ap.add_argument("--k", type=int, nargs="+", default=[2, 4])
    ap.add_argument("--running-time", type=float, default=1.0, help="phase-2 CPU s")
    ap.add_argument("--checkpoints", type=float, nargs="+", default=[0.25, 0.5, 1.0])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--dense-step", type=float, default=0.02,
                    help="dense variants: states at most this x the map's larger side apart")
    ap.add_argument("--simplify-time", type=float, default=0.05,
                    help="CPU s of OMPL's PathSimplifier.simplify for the baseline (0: none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=os.path.join(ROOT, "reports", "hybridization.json"))
    args = ap.parse_args(argv)
    for p in args.planners:
        PlannerSpec(p)  # raises on an unknown name
    if min(args.k) < 1 or args.workspaces < 1 or not args.running_time > 0:
        ap.error("--k, --workspaces and --running-time must be positive")
    if not all(0 < f <= 1 for f in args.checkpoints):
        ap.error("--checkpoints are fractions of the running time in (0, 1]")
    args.k = sorted(set(args.k))
    args.argv = ["python", "-m", MODULE, *(sys.argv[1:] if argv is None else argv)]
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    report = run_study(args)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    tmp = args.out + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(dumps(report))
    os.replace(tmp, args.out)
    pct = lambda v: "n/a" if v is None else f"{100 * v:.2f}%"  # noqa: E731
    ms = lambda v: "n/a" if v is None else f"{1e3 * v:.1f} ms"  # noqa: E731
    for planner, by_k in report["headline"].items():
        for k, by_v in by_k.items():
            for variant, h in by_v.items():
                worth = "n/a" if h["worth_s"] is None else f"{h['worth_s']:.3f} s"
                _log(f"{planner} k={k} {variant}: hybrid {pct(h['mean_rel_improvement'])} "
                     f"shorter than the best instance, improved in "
                     f"{pct(h['share_improved'])} of cases, {ms(h['hybrid_cpu_s_mean'])} CPU "
                     f"(p95 {ms(h['hybrid_cpu_s_p95'])}); worth {worth} of late planning; "
                     f"simplifying the best path instead: "
                     f"{pct(h.get('best_simplified_rel_improvement'))}")
    _log(f"wrote {args.out} ({report['meta']['cpu_s']:.0f} CPU s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
