"""`metareason bench routes`: long routes through doors on building maps, per planner, plain and
guided (offline/bench/routes_bench.py says what is measured)."""
from __future__ import annotations

from metareason_ros.core import defaults

SIZES_M = (1.0, 4.0, 16.0)
PLANNERS = ("RRTstar", "InformedRRTstar", "PRMstar", "LazyPRMstar", "BITstar")


def add_parser(bsub) -> None:
    p = bsub.add_parser(
        "routes", help="first solutions, cost and budget on long routes through doors",
        description="Seeded routes of 10-140 m (straight line) on building maps (8 m rooms, "
                    "1.2 m doors, 0.05 m cells, a 0.5 x 0.4 m base) of 1, 4 and 16 M cells: "
                    "per planner, plain and with guided sampling, the first-solution "
                    "success, its time, the final cost over the relaxed lower bound and over "
                    "the best cost any run reached, the wall time over phase1 + running "
                    "time, CPU per wall second; optionally the same routes through "
                    "planner_node. JSON out, and a plot with --plot.")
    p.add_argument("--sizes", nargs="+", type=float, default=list(SIZES_M),
                   help="map sizes in M cells (default 1 4 16)")
    p.add_argument("--planners", nargs="+", default=list(PLANNERS))
    p.add_argument("--routes", type=int, default=20, help="routes per map (default 20)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--phase1-time", type=float, default=2.0, help="default 2 s")
    p.add_argument("--running-time", type=float, default=defaults.RUNNING_TIME,
                   help="default %(default)s s")
    p.add_argument("--guides", nargs="+", default=["off", "on"], choices=["off", "on"])
    p.add_argument("--node", type=float, nargs="*", default=(), metavar="M_CELLS",
                   help="also through planner_node on these map sizes (make_plan, its "
                        "defaults)")
    p.add_argument("--plot", default=None, help="write a plot (PNG) of the summaries here")
    p.add_argument("--out", default=None, help="also write the JSON to this file")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.cli.common import emit_json
    from metareason_ros.offline.bench.routes_bench import routes_bench
    from metareason_ros.offline.plotting import routes_figure

    out = routes_bench(args.sizes, args.planners, args.routes, args.seed, args.phase1_time,
                       args.running_time, tuple(args.guides), tuple(args.node or ()))
    if args.plot:
        routes_figure(out, args.plot)
    emit_json(out, args.out)
    return 0
