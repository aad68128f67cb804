"""`metareason bench clock`: is the work clock proportional to the planner's CPU time?

For each planner and budget R, runs on the work clock (same workspaces and seeds at every R) and
reports CPU seconds / work-clock seconds per run: its median per (planner, R, work model) and,
per run, its ratio to the same problem's 1 s value (the budget-proportionality that datasets on
the work clock need: within 1 +/- 0.15 at every budget is the target). A seeded work-clock run
repeats the same work exactly, so ``--repeats`` reruns it and keeps the least CPU time: on a
shared virtual machine the same run's CPU time varies up to twofold from minute to minute.
"""
from __future__ import annotations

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
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.bench.clock_bench import clock_bench
    from metareason_ros.cli.common import emit_json

    if not 1 <= args.problems <= len(PROBLEMS):
        print(f"--problems: give 1..{len(PROBLEMS)}")
        return 2
    if args.repeats < 1:
        print("--repeats: give 1 or more")
        return 2
    out = clock_bench(PROBLEMS[:args.problems], args.planners, args.budgets, args.models,
                      args.repeats)
    emit_json(out, args.out)
    return 0
