"""`metareason bench clock`: is the work clock proportional to the planner's CPU time?

For each planner and budget R, runs on the work clock (same workspaces and seeds at every R) and
reports CPU seconds / work-clock seconds per run: its median per (planner, R, work model) and,
per run, its ratio to the same problem's 1 s value (the budget-proportionality that datasets on
the work clock need: within 1 +/- 0.15 at every budget is the target). A seeded work-clock run
repeats the same work exactly, so ``--repeats`` reruns it and keeps the least CPU time: on a
shared virtual machine the same run's CPU time varies up to twofold from minute to minute.
"""
from __future__ import annotations

import statistics
import time
import os

PROBLEMS = (("forest", 84), ("two_passages", 5), ("forest", 12), ("two_passages", 40),
            ("maze", 3), ("rooms", 7))


def add_parser(bsub) -> None:
    p = bsub.add_parser(
        "clock", help="work clock vs CPU time per planner and budget",
        description="CPU seconds per work-clock second, per planner and budget, for the "
                    "work models of --models (the current one by default; v1 and v2 for older "
                    "data); "
                    "same problems and seeds at every budget.")
    p.add_argument("--planners", nargs="+", default=["RRTstar", "PRMstar", "LazyPRMstar"])
    p.add_argument("--budgets", nargs="+", type=float, default=[1.0, 2.0, 5.0])
    p.add_argument("--problems", type=int, default=4, help=f"how many of {len(PROBLEMS)} "
                   "fixed (distribution, seed) problems (default 4)")
    from metareason_ros.core.planning.planner import WORK_MODEL, WORK_MODELS

    p.add_argument("--models", nargs="+", default=[WORK_MODEL], choices=sorted(WORK_MODELS),
                   help=f"work models (default {WORK_MODEL})")
    p.add_argument("--repeats", type=int, default=3, help="runs of each (problem, planner, "
                   "budget), interleaved; the least CPU time counts (default 3)")
    p.add_argument("--json", action="store_true", help="print JSON only (the default output)")
    p.add_argument("--out", default=None, help="also write the JSON to this file")
    p.set_defaults(func=run)


def run(args) -> int:
    from metareason_ros.offline.generation import distributions
    from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext, RunConfig
    from metareason_ros.cli.bench import machine_info
    from metareason_ros.cli.common import emit_json

    if not 1 <= args.problems <= len(PROBLEMS):
        print(f"--problems: give 1..{len(PROBLEMS)}")
        return 2
    if args.repeats < 1:
        print("--repeats: give 1 or more")
        return 2

    t0 = time.monotonic()
    load_start = os.getloadavg()[0]
    rows = []
    for env, seed in PROBLEMS[:args.problems]:
        pr = distributions.sample(env, seed)
        ctx = PlanningContext(pr.workspace)
        mine = {}
        for _ in range(args.repeats):
            for model in args.models:
                for name in args.planners:
                    for budget in args.budgets:
                        cfg = RunConfig(running_time=budget, steps=50, seed=3, clock="work",
                                        work_model=model)
                        c0 = time.process_time()
                        res = ctx.plan(pr.start, pr.goal, PlannerSpec(name), cfg)
                        cpu = time.process_time() - c0
                        row = mine.setdefault((model, name, budget), {
                            "problem": f"{env}:{seed}", "model": model, "planner": name,
                            "budget": budget, "cpu_s_all": [],
                            "clock_s": round(res.clock_seconds, 3)})
                        row["cpu_s_all"].append(round(cpu, 3))
        for row in mine.values():
            row["cpu_s"] = min(row["cpu_s_all"])
            row["ratio"] = round(row["cpu_s"] / row["clock_s"], 4)
            rows.append(row)
    summary = {}
    for model in args.models:
        for name in args.planners:
            mine = [r for r in rows if r["model"] == model and r["planner"] == name]
            base = {r["problem"]: r["ratio"] for r in mine if r["budget"] == args.budgets[0]}
            per_budget = {}
            for budget in args.budgets:
                sel = [r for r in mine if r["budget"] == budget]
                rel = [r["ratio"] / base[r["problem"]] for r in sel if r["problem"] in base]
                per_budget[f"{budget:g}"] = {
                    "cpu_per_clock_s_median": round(statistics.median(r["ratio"] for r in sel),
                                                    3),
                    f"vs_{args.budgets[0]:g}s_median": round(statistics.median(rel), 3),
                    f"vs_{args.budgets[0]:g}s_min": round(min(rel), 3),
                    f"vs_{args.budgets[0]:g}s_max": round(max(rel), 3)}
            summary.setdefault(model, {})[name] = per_budget
    out = {"bench": "clock", **machine_info(), "repeats": args.repeats, "summary": summary,
           "runs": rows,
           "load_average_1min": {"start": round(load_start, 2),
                                 "end": round(os.getloadavg()[0], 2)},
           "bench_seconds": round(time.monotonic() - t0, 1)}
    emit_json(out, args.out)
    return 0
