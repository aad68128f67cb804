"""`metareason bench ros`: decision latency over ROS 2 between the two node processes.

planner_node and metareasoner_node run as processes (localhost DDS, a domain of their own) on
the two-passage sample map; the planner writes per-step timings (``timing_log`` parameter), and
this command reads them:

- ``decision_round_trip_ms_p50/p99``: a profile step published (planner node) -> the decision
  for that step received by the planner (its decision thread), over every answered step;
- ``stop_to_response_ms_p50/p99``: a stop decision received -> the make_plan response leaving
  the service callback (solve() returning, path verified and converted);
- ``steps_on_time``: share of decision steps published within 20% of their period of the
  nominal time (first solution + i x running_time / T);
- ``steps_on_time_core_only``: the same share for the planning core alone in this process (no
  ROS, same planner and map), measured in the same run: how much of the lateness is the
  machine's rather than the nodes'.
The meta-reasoner uses the built-in ``fraction`` policy (stop at --stop-fraction of the running
time), so every episode has both continue decisions and one stop.
"""
from __future__ import annotations

from metareason_ros.core import defaults

# a scenario setting of this command's own (its reports were made with it), not the planner's
# default running time (core/defaults.py)
SCENARIO_RUNNING_TIME = 2.0

import sys

from metareason_ros.cli.common import emit_json


def add_parser(bsub) -> None:
    p = bsub.add_parser(
        "ros", help="decision round trip, stop-to-response and on-time profile steps between "
                    "planner_node and metareasoner_node processes",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true", help="print JSON only (the default output)")
    p.add_argument("--episodes", type=int, default=10, help="planning requests (default 10)")
    p.add_argument("--running-time", type=float, default=SCENARIO_RUNNING_TIME,
                   help="seconds (default 2: the benchmark's scenario)")
    p.add_argument("--steps", type=int, default=defaults.STEPS,
                   help="decision steps T (default %(default)s)")
    p.add_argument("--planner", default=defaults.PLANNER)
    p.add_argument("--stop-fraction", type=float, default=0.8,
                   help="the meta-reasoner stops at this share of the running time")
    p.add_argument("--core-episodes", type=int, default=3,
                   help="core-only baseline runs for steps_on_time_core_only (0: skip)")
    p.add_argument("--domain-id", type=int, default=None)
    p.add_argument("--out", default=None, help="also write the JSON to this file")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.bench.ros_bench import NodesDidNotComeUp, ros_bench

    try:
        out = ros_bench(args.episodes, args.running_time, args.steps, args.planner,
                        args.stop_fraction, args.core_episodes, args.domain_id)
    except NodesDidNotComeUp as exc:
        for log in exc.logs:
            print(log, file=sys.stderr)
        print(f"metareason bench ros: {exc}", file=sys.stderr)
        return 2
    emit_json(out, args.out)
    return 0
