"""`metareason bench policies`: transition-model estimation, value iteration, decision latency."""
from __future__ import annotations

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


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.bench.policies_bench import policies_bench

    emit_json(policies_bench(args.quick), args.out)
    return 0
