"""`metareason bench ...`: speed measurements printed as one JSON object (not timed tests)."""
from __future__ import annotations

import importlib
import sys

from metareason_ros.cli.common import emit_json

BENCH_PLANNERS = ("RRTstar", "PRMstar", "LazyPRMstar", "BITstar", "InformedRRTstar")


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks (JSON out)",
                       description="Speed benchmarks; each prints one JSON object.")
    bsub = p.add_subparsers(dest="bench_target", metavar="<target>")
    bp = bsub.add_parser(
        "planner", help="collision checking, profile recording overhead, stop latency, "
                        "iterations/s (vs native C++ OMPL where libompl-dev is installed)",
        description="Measures, in one run on the two-passage benchmark problem "
                    "(two_passages seed 0): trivial_checks_per_s, state_checks_per_s, "
                    "motion_checks_per_s, profile_overhead, stop_latency_ms_p50/p99, "
                    "iterations_per_s and native_iterations_per_s.")
    bp.add_argument("--quick", action="store_true", help="small sizes (under 60 s)")
    bp.add_argument("--json", action="store_true", help="print JSON only (the default output)")
    bp.add_argument("--planners", nargs="+", default=list(BENCH_PLANNERS))
    bp.add_argument("--no-native", action="store_true", help="skip the native C++ comparison")
    bp.add_argument("--out", default=None, help="also write the JSON to this file")
    bp.set_defaults(func=run_planner_bench)
    # Other targets live beside their subsystem: module bench_<target> with add_parser(bsub).
    for target in ("generate", "policies", "normaliser", "ros", "clock", "map", "costmap",
                   "instances", "routes"):
        try:
            module = importlib.import_module(f"{__package__}.bench_{target}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__package__}.bench_{target}":
                raise
            continue
        module.add_parser(bsub)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])



def run_planner_bench(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.bench.planner_bench import planner_bench

    out = planner_bench(args.planners, quick=args.quick, native=not args.no_native)
    emit_json(out, args.out)
    sys.stdout.flush()
    return 0
