"""`metareason bench normaliser`: prediction time per normaliser on a 500 x 500 map."""
from __future__ import annotations

from metareason_ros.cli.common import emit_json


def add_parser(bsub) -> None:
    p = bsub.add_parser(
        "normaliser", help="predict_ms_p50/p99 per normaliser on a 500 x 500 map",
        description="Times predict(workspace, start, goal) on 20 problems of the two_passages "
                    "distribution (500 x 500 cells), after a warm-up, one torch thread. "
                    "predict_ms_*: per request on a map prepared when it arrived (what "
                    "metareasoner_node pays per episode: it calls prepare(map) on each new map); "
                    "new_map_ms_*: prepare + predict on a fresh map (no cache helps); "
                    "prepare_ms_*: the per-map part alone. The CNN is read from --models when "
                    "present; otherwise an untrained network of the same architecture is timed "
                    "(the time is the same) and the JSON says so.")
    p.add_argument("--models", default=None, help="model directory (default: the package's)")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--json", action="store_true", help="print JSON (the default output)")
    p.add_argument("--out", default=None, help="also write the JSON to this file")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.bench.normaliser_bench import normaliser_bench

    emit_json(normaliser_bench(args.models, args.repeats), args.out)
    return 0
