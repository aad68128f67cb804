"""Fit a planner's work clock to its CPU time: long runs on fixed problems, the work counters and
the process CPU time read at every profile step, and non-negative least squares of CPU seconds
on the counters, in ratio space and with a level of its own per run: the clock must stay
proportional to CPU time as a run goes on (at every budget), not be right on average.

    .venv/bin/python -m metareason_ros.offline.generation.fit_work_model --planner LazyPRMstar
        [--time 8] [--problems 8] [--terms live_search removals] [--trace-on EARLIER_FIT.json]
        > fit.json

A clock whose events depend on the clock itself (PRM*'s slices end every 5 ms of it) is fitted
in rounds: ``--trace-on`` runs the traces on the clock of an earlier fit's coefficients.

Prints JSON: the coefficients per term (CPU seconds per unit, ``WorkModel``'s fields), and per
run the CPU / clock ratio (fitted and --model's) when the clock reads 1, 2 and 5 s and at the end (what `metareason bench
clock` then measures on other seeds). Run it on an otherwise idle machine: CPU time read under
load runs high.
"""
import argparse
import dataclasses
import json
import sys
import time

import numpy as np
from scipy.optimize import nnls

from metareason_ros.core.planning.planner import (WORK_MODEL, WORK_MODELS, PlannerSpec,
                                                  PlanningContext, RunConfig, work_model)
from metareason_ros.offline.generation import distributions

# the distributions and seeds of the fit; `metareason bench clock` measures on its own problems
PROBLEMS = (("two_passages", 101), ("forest", 101), ("maze", 101), ("bugtrap", 101),
            ("rooms", 101), ("two_passages", 102), ("forest", 102), ("maze", 102))
TERMS = ("states", "iterations", "growth", "search", "live_search", "removals", "slice_search")


def trace(ctx, pr, planner: str, seconds: float, model: str, seed: int) -> list:
    """(CPU s, counters) at each of 100 steps of a ``seconds``-long work-clock run."""
    rows = []

    def on_sample(step, t, cost):
        run = ctx.run_in_progress
        rows.append({"cpu": time.process_time() - c0, **run.counters()})

    cfg = RunConfig(running_time=seconds, steps=100, seed=seed, clock="work",
                    work_model=model, phase1_time=seconds)
    c0 = time.process_time()
    ctx.plan(pr.start, pr.goal, PlannerSpec(planner), cfg, on_sample=on_sample)
    return rows


def fit(runs: list, terms: tuple, rounds: int = 20) -> np.ndarray:
    """Coefficients c >= 0 with CPU ~ a_run * (counters . c): each run may have its own level
    a_run (a map that costs more per unit of work everywhere), the shape must be shared, since
    the clock's duty is to stay proportional to CPU time as a run goes on. Alternates NNLS for c
    (in ratio space) with the closed-form a_run; c is scaled so that the median a_run is 1."""
    Xs, ys = [], []
    for run in runs:
        rows = [r for r in run["rows"] if r["cpu"] > 0.05]  # the first steps: set-up noise
        if rows:
            Xs.append(np.array([[r[t] for t in terms] for r in rows], float))
            ys.append(np.array([r["cpu"] for r in rows], float))
    a = np.ones(len(Xs))
    for _ in range(rounds):
        A = np.vstack([ai * X / y[:, None] for ai, X, y in zip(a, Xs, ys)])
        c, _ = nnls(A, np.ones(len(A)))
        for j, (X, y) in enumerate(zip(Xs, ys)):
            z = X @ c / y
            a[j] = z.sum() / max((z * z).sum(), 1e-300)
    return c * float(np.median(a))


def _register_fit(planner: str, base: str, path: str) -> str:
    """Register the clock of an earlier fit (this process only) and return its name."""
    with open(path) as f:
        coef = json.load(f)["coefficients"]
    field = {"states": "per_state", "iterations": "per_iteration", "growth": "per_growth",
             "search": "per_search", "live_search": "per_live_search",
             "removals": "per_removal", "slice_search": "per_slice_search"}
    old = work_model(planner, base)
    zero = {f: 0.0 for f in field.values()}
    model = dataclasses.replace(old, **{**zero, **{field[t]: c for t, c in coef.items()}})
    WORK_MODELS["earlier-fit"] = dict(WORK_MODELS[base], **{planner: model})
    return "earlier-fit"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--planner", default="LazyPRMstar")
    ap.add_argument("--time", type=float, default=8.0, help="work-clock seconds per run")
    ap.add_argument("--problems", type=int, default=len(PROBLEMS))
    ap.add_argument("--model", default=WORK_MODEL, help="the work model whose exponent and clock "
                    "the runs use (the counters do not depend on it but for growth's exponent)")
    ap.add_argument("--terms", nargs="+", default=list(TERMS), choices=TERMS)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--trace-on", default=None, metavar="FIT_JSON",
                    help="run the traces on the clock of this earlier fit's coefficients "
                         "(the planner's; the exponent and other planners from --model)")
    args = ap.parse_args(argv)
    if args.trace_on:
        args.model = _register_fit(args.planner, args.model, args.trace_on)
    runs = []
    for env, seed in PROBLEMS[:args.problems]:
        pr = distributions.sample(env, seed)
        ctx = PlanningContext(pr.workspace)
        rows = trace(ctx, pr, args.planner, args.time, args.model, args.seed)
        runs.append({"problem": f"{env}:{seed}", "rows": rows})
        print(f"{env}:{seed}: {len(rows)} steps, {rows[-1]['cpu'] if rows else 0:.1f} CPU-s",
              file=sys.stderr)
    terms = tuple(args.terms)
    coef = fit(runs, terms)
    old = work_model(args.planner, args.model)
    per_run = []
    for run in runs:
        rows = run["rows"]
        if not rows:
            continue
        clock = np.array([sum(c * r[t] for c, t in zip(coef, terms)) for r in rows])
        cpu = np.array([r["cpu"] for r in rows])
        old_clock = np.array([old.seconds(**{t: r[t] for t in TERMS}) for r in rows])
        at = {}  # CPU / clock when each clock reaches 1, 2 and 5 s, and at the end
        for name, clk in (("fitted", clock), (args.model, old_clock)):
            for sec in (1.0, 2.0, 5.0):
                i = int(np.searchsorted(clk, sec))
                if i < len(clk):
                    at.setdefault(f"{sec:g}", {})[name] = round(float(cpu[i] / clk[i]), 3)
            at.setdefault("end", {"cpu_s": round(float(cpu[-1]), 2)})[name] = \
                round(float(cpu[-1] / clk[-1]), 3)
        per_run.append({"problem": run["problem"], "ratio_at_clock_s": at})
    for name in ("fitted", args.model):  # the bench's figure: the 5 s ratio over the 1 s one
        q = [r["ratio_at_clock_s"]["5"][name] / r["ratio_at_clock_s"]["1"][name] for r in per_run
             if name in r["ratio_at_clock_s"].get("5", {}) and name in r["ratio_at_clock_s"]["1"]]
        if q:
            print(f"{name}: 5 s / 1 s ratio median {np.median(q):.3f}, range "
                  f"{min(q):.3f}-{max(q):.3f} over {len(q)} runs", file=sys.stderr)
    out = {"planner": args.planner, "time": args.time, "terms": list(terms),
           "coefficients": {t: float(c) for t, c in zip(terms, coef)},
           "model": args.model, "seed": args.seed, "runs": per_run,
           "date": time.strftime("%Y-%m-%d")}
    json.dump(out, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
