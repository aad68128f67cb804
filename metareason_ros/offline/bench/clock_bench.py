"""`metareason bench clock`: is the work clock proportional to the planner's CPU time?

For each planner and budget R, runs on the work clock (same workspaces and seeds at every R) and
reports CPU seconds / work-clock seconds per run: its median per (planner, R, work model) and,
per run, its ratio to the same problem's value at the first budget. A seeded work-clock run
repeats the same work exactly, so ``repeats`` reruns it and keeps the least CPU time: on a
shared virtual machine the same run's CPU time varies up to twofold from minute to minute.
"""
from __future__ import annotations

import os
import statistics
import time

from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext, RunConfig
from metareason_ros.offline.bench.machine import machine_info
from metareason_ros.offline.generation import distributions


def clock_bench(problems, planners, budgets, models, repeats: int) -> dict:
    """``problems``: (distribution, seed) pairs; ``models``: work models; the JSON as a dict."""
    t0 = time.monotonic()
    load_start = os.getloadavg()[0]
    rows = []
    for env, seed in problems:
        pr = distributions.sample(env, seed)
        ctx = PlanningContext(pr.workspace)
        mine = {}
        for _ in range(repeats):
            for model in models:
                for name in planners:
                    for budget in budgets:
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
    for model in models:
        for name in planners:
            mine = [r for r in rows if r["model"] == model and r["planner"] == name]
            base = {r["problem"]: r["ratio"] for r in mine if r["budget"] == budgets[0]}
            per_budget = {}
            for budget in budgets:
                sel = [r for r in mine if r["budget"] == budget]
                rel = [r["ratio"] / base[r["problem"]] for r in sel if r["problem"] in base]
                per_budget[f"{budget:g}"] = {
                    "cpu_per_clock_s_median": round(statistics.median(r["ratio"] for r in sel),
                                                    3),
                    f"vs_{budgets[0]:g}s_median": round(statistics.median(rel), 3),
                    f"vs_{budgets[0]:g}s_min": round(min(rel), 3),
                    f"vs_{budgets[0]:g}s_max": round(max(rel), 3)}
            summary.setdefault(model, {})[name] = per_budget
    return {"bench": "clock", **machine_info(), "repeats": repeats, "summary": summary,
            "runs": rows,
            "load_average_1min": {"start": round(load_start, 2),
                                  "end": round(os.getloadavg()[0], 2)},
            "bench_seconds": round(time.monotonic() - t0, 1)}
