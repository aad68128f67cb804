"""`metareason bench costmap`: answer latency while Nav2's global costmap is republished at 1 Hz.

planner_node and metareasoner_node run as processes (localhost DDS, a domain of their own) with
``map_kind: costmap``, their ``map`` remapped onto ``global_costmap/costmap`` and subscribed as
Nav2 Jazzy publishes it (reliable, transient local, depth 1). This command publishes there, at
``--rate`` Hz, a Nav2-inflated costmap (nav2_costmap.py: lethal obstacles, the inscribed band,
decaying inflation) of a rooms-and-doors building of at least ``--cells`` cells, with a 0.6 m
obstacle that moves on every message (so every message is a changed map), and sends
ComputePathToPose goals between neighbouring rooms one after another:

- ``first_build_s``: the first map's collision structures (the planner's own figure),
  ``first_ready_s``: from the first message to the planner saying the map is ready, and
  ``metareasoner_ready_s``: to the meta-reasoner having it (goals start then);
- ``answer_s_p50/p95/max``: goal sent -> result received, and ``overhead_s_p50/max``: that
  minus the episode's own planning time (what a request spent besides planning);
- the same with the prefix ``static_`` for ``--static-episodes`` goals sent first, on the first
  costmap alone: a baseline on the same machine at the same time (the difference is what the
  updates cost a request);
- ``maps_published`` / ``maps_built_during_goals``.
Target: ``answer_s_p95 <= running_time + 0.5``.
"""
from __future__ import annotations

from metareason_ros.core import defaults

import sys

from metareason_ros.cli.common import emit_json


def add_parser(bsub) -> None:
    p = bsub.add_parser(
        "costmap", help="answer latency with Nav2's global costmap republished at 1 Hz "
                        "(map_kind costmap, a moving obstacle)",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("--cells", type=int, default=1_500_000, help="map cells (default 1.5 M)")
    p.add_argument("--episodes", type=int, default=20,
                   help="goals sent while the costmap updates (default 20)")
    p.add_argument("--static-episodes", type=int, default=10,
                   help="goals sent first, on the first costmap alone: the baseline (default 10)")
    p.add_argument("--running-time", type=float, default=defaults.RUNNING_TIME,
                   help="seconds (default 1, the shipped models' budget)")
    p.add_argument("--steps", type=int, default=50, help="decision steps T (default 50)")
    p.add_argument("--rate", type=float, default=1.0, help="costmap messages per second")
    p.add_argument("--planner", default=defaults.PLANNER)
    p.add_argument("--domain-id", type=int, default=None)
    p.add_argument("--out", default=None, help="also write the JSON to this file "
                   "(e.g. reports/bench_costmap.json)")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.bench.costmap_bench import costmap_bench

    try:
        out = costmap_bench(args.cells, args.episodes, args.static_episodes, args.running_time,
                            args.steps, args.rate, args.planner, args.domain_id)
    except RuntimeError as exc:
        print(f"metareason bench costmap: {exc}", file=sys.stderr)
        return 2
    emit_json(out, args.out)
    return 0
