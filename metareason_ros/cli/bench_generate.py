"""`metareason bench generate`: dataset-generation throughput and 2-worker scaling."""
from __future__ import annotations

from metareason_ros.cli.common import emit_json

# The fixed small spec the numbers refer to (documented in the README).
BENCH_SPEC = dict(env="two_passages", planner="RRTstar", workspaces=6, runs_per_workspace=4,
                  running_time=0.5, steps=200, seed=123, clock="work")
BENCH_REFERENCE = dict(planners=("RRTstar",), seeds=1, running_time=1.0)


def add_parser(bsub) -> None:
    p = bsub.add_parser("generate", help="profiles per core-minute and 2-worker scaling",
                        description="Generates the fixed small spec "
                                    f"{BENCH_SPEC} (reference {BENCH_REFERENCE}) with 1 and "
                                    "with 2 local workers and prints profiles_per_core_minute "
                                    "and scaling_2_workers (throughput 2 / throughput 1).")
    p.add_argument("--json", action="store_true", help="print JSON (the default output)")
    p.add_argument("--out", default=None, help="also write the JSON to this file")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.generation.datasets import GenerateSpec, ReferenceSpec
    from metareason_ros.offline.bench.generate_bench import generate_bench

    spec = GenerateSpec(**BENCH_SPEC, reference=ReferenceSpec(**BENCH_REFERENCE))
    emit_json(generate_bench(spec), args.out)
    return 0
