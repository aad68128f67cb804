"""`metareason bench instances`: one and k planner instances through the nodes, wall clock.

planner_node (``instances: k``, steady clock) and metareasoner_node (shipped models) run as
processes over localhost DDS on the bundled sample map; the same request (the sample's start
and goal) is answered ``--requests`` times per k, in alternating blocks of k so that a change in
the machine's load falls on each k alike. Per request: the path cost at the stop, the planning
time (request to answer), the stop step, the meta-reasoner's predicted optimum and the
utility U = w q - (1 - w) t computed as ``metareason demo`` does (q against the predicted
optimum, t = phase-2 time / running time), and the CPU seconds the planning workers used,
so the CPU an instance needs per second of planning is measured, not guessed.
"""
from __future__ import annotations

from metareason_ros.core import defaults


def add_parser(bsub) -> None:
    p = bsub.add_parser(
        "instances", help="1 vs k planner instances per request through the nodes (wall "
                          "clock): cost at the stop, planning time, utility, worker CPU",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("--k", type=int, nargs="+", default=[1, 2], help="instance counts (default "
                   "1 2)")
    p.add_argument("--requests", type=int, default=12, help="requests per k (default 12)")
    p.add_argument("--blocks", type=int, default=2, help="alternating blocks per k (default 2)")
    p.add_argument("--planner", default=defaults.PLANNER)
    p.add_argument("--policy", default="dos")
    p.add_argument("--w", type=float, default=defaults.W)
    p.add_argument("--running-time", type=float, default=defaults.RUNNING_TIME)
    p.add_argument("--json", action="store_true", help="print JSON only (the default output)")
    p.add_argument("--out", default=None, help="also write the JSON to this file")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.bench.instances_bench import instances_bench
    from metareason_ros.cli.common import emit_json

    emit_json(instances_bench(args.k, args.requests, args.blocks, args.planner, args.policy,
                              args.w, args.running_time), args.out)
    return 0
