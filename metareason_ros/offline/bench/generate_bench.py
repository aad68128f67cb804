"""`metareason bench generate`: dataset-generation throughput and 2-worker scaling."""
from __future__ import annotations

import tempfile
import time

from metareason_ros.offline.bench.machine import machine_info
from metareason_ros.offline.generation.datasets import GenerateSpec, generate


def generate_bench(spec: GenerateSpec) -> dict:
    """Generates ``spec`` with 1 and with 2 local workers (each into a fresh directory): the
    profiles per core-minute, per minute and the 2-worker scaling, as a JSON-ready dict."""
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
    return result
