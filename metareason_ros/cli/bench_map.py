"""`metareason bench map`: the collision structures' cost against the map's size.

For synthetic building (rooms and doors) and scattered-obstacle maps at 0.05 m of 0.25, 1, 4 and
16 M cells and a 0.5 m x 0.4 m base, each measured in a fresh process of its own (so the peak
resident memory is that map's): the time to build the C-space map, the time to apply a 1%
change (``CSpaceMap.update``), the bytes of the structures, the process's peak resident
memory, the share of cells decided by clearance alone, and RRT* iterations per second on the
map (work clock, so the same work at any load). Then the log-log slope of time and memory
against cells. The paper's 500 x 500 maps with the L robot are measured in both storage modes
(the FFT cube they use, and band mode) beside each other.
"""
from __future__ import annotations

SIZES_M = (0.25, 1.0, 4.0, 16.0)


def add_parser(bsub) -> None:
    p = bsub.add_parser(
        "map", help="C-space map build / update time and memory against map size",
        description="Build and 1%%-update times, structure bytes and peak resident memory of "
                    "the collision structures for building and scattered maps of 0.25-16 M "
                    "cells at 0.05 m (0.5 x 0.4 m base), their log-log slopes, and the "
                    "paper's 500 x 500 maps with the L robot in both storage modes. Each map "
                    "in a fresh process.")
    p.add_argument("--sizes", nargs="+", type=float, default=list(SIZES_M),
                   help="map sizes in millions of cells (default 0.25 1 4 16)")
    p.add_argument("--kinds", nargs="+", default=["building", "scattered"],
                   choices=["building", "scattered"])
    p.add_argument("--cube-up-to", type=float, default=1.0, help="also time the FFT cube "
                   "mode on the synthetic maps up to this many M cells (default 1; the cube "
                   "is 64 bytes a cell)")
    p.add_argument("--plan-time", type=float, default=0.5, help="work-clock seconds of the "
                   "RRT* run on each map (0: none; default 0.5)")
    p.add_argument("--node", type=float, nargs="*", default=None, metavar="M_CELLS",
                   help="instead: through planner_node (a process over localhost DDS), a "
                   "building map of these M cells (default 16) published, make_plan 1 s "
                   "later, then a 1%% change and make_plan again; answer times from the "
                   "map's publication and the peak resident memory of the node's processes")
    p.add_argument("--running-time", type=float, default=0.5, help="the node's running_time "
                   "(with --node; default 0.5 s)")
    p.add_argument("--json", action="store_true", help="print JSON only (the default output)")
    p.add_argument("--out", default=None, help="also write the JSON to this file")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.bench.map_bench import map_bench, map_node_bench
    from metareason_ros.cli.common import emit_json

    if args.node is not None:
        out = map_node_bench(args.node or [16.0], args.running_time)
    else:
        out = map_bench(args.sizes, args.kinds, args.cube_up_to, args.plan_time)
    emit_json(out, args.out)
    return 0
