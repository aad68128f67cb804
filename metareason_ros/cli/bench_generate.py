"""`metareason bench generate`: dataset-generation throughput and 2-worker scaling."""
from __future__ import annotations

import tempfile
import time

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
    from metareason_ros.offline.generation.datasets import GenerateSpec, ReferenceSpec, generate
    from metareason_ros.cli.bench import machine_info

    spec = GenerateSpec(**BENCH_SPEC, reference=ReferenceSpec(**BENCH_REFERENCE))
    n_profiles = spec.workspaces * spec.runs_per_workspace
    result = {"bench": "generate", "spec": spec.to_dict(), "machine": machine_info()}
    rates = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.monotonic()
            summary = generate(spec, out, workers=workers, progress=False)
            wall = time.monotonic() - t0
        rates[workers] = n_profiles / wall
        result[f"wall_s_{workers}_workers"] = round(wall, 2)
        if workers == 1:
            result["profiles_per_core_minute"] = round(n_profiles / (summary.core_seconds / 60),
                                                       2)
            result["core_seconds_1_worker"] = round(summary.core_seconds, 1)
    result["profiles_per_minute_1_worker"] = round(60 * rates[1], 2)
    result["profiles_per_minute_2_workers"] = round(60 * rates[2], 2)
    result["scaling_2_workers"] = round(rates[2] / rates[1], 3)
    emit_json(result, args.out)
    return 0
