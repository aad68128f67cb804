"""`metareason plan`: one real anytime planning run, its profile printed and pictured."""
from __future__ import annotations

import math

import numpy as np
import yaml

from metareason_ros.cli.common import (add_footprint_arg, add_planner_args, dump_json,
                                       planner_from_args, pose, robot_from_args)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "plan", help="run one anytime planning request and show its performance profile",
        description="Plan on a map_server map (default: the bundled two-passage sample) for the "
                    "L-shaped robot (or --footprint), print the performance profile and write a PNG of the map, "
                    "the path and the profile.")
    p.add_argument("--map", default=None, help="map_server YAML (default: bundled sample)")
    p.add_argument("--start", nargs=3, metavar=("X", "Y", "YAW"), default=None,
                   help="start pose in the map frame (default: the sample's)")
    p.add_argument("--goal", nargs=3, metavar=("X", "Y", "YAW"), default=None,
                   help="goal pose in the map frame (default: the sample's)")
    add_planner_args(p)
    add_footprint_arg(p)
    p.add_argument("--out", default="metareason_plan.png", help="PNG to write")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def load_map_and_poses(path, start, goal):
    from metareason_ros.core.world.workspace import Workspace
    from metareason_ros.data import SAMPLE_MAP

    path = path or SAMPLE_MAP
    ws = Workspace.from_yaml(path)
    with open(path, encoding="utf-8") as f:
        meta = yaml.safe_load(f)
    for name, value in (("start", start), ("goal", goal)):
        if value is None and name not in meta:
            raise ValueError(f"--{name}: required, the map {path!r} names no default {name}")
    start = pose(start, "--start") if start is not None else pose(meta["start"],
                                                                    f"{path}: start")
    goal = pose(goal, "--goal") if goal is not None else pose(meta["goal"], f"{path}: goal")
    return ws, start, goal, path


def run(args) -> int:
    from metareason_ros.core.planning.planner import PlanningContext
    from metareason_ros.offline.plotting import plan_figure

    ws, start, goal, path = load_map_and_poses(args.map, args.start, args.goal)
    spec, cfg = planner_from_args(args, ws)
    robot = robot_from_args(args)
    if args.instances < 1:
        raise ValueError(f"--instances: must be 1 or more, got {args.instances}")
    if args.instances > 1:  # k worker processes; the best cost of any at each step
        from metareason_ros.core.planning.pool import PlanningWorkerPool

        pool = PlanningWorkerPool(args.instances, robot)
        try:
            pool.build(ws)
            res = pool.plan(start, goal, spec, cfg)
        finally:
            pool.close()
    else:
        ctx = PlanningContext(ws, robot)
        res = ctx.plan(start, goal, spec, cfg)  # a PlanningError (bad input): stderr, exit 2
    prof = res.profile
    summary = {"map": path, "planner": spec.name, "params": spec.params, "start": start,
               "goal": goal, "status": res.status, "stop_reason": res.stop_reason,
               "cost": res.cost if math.isfinite(res.cost) else None,
               "verified": res.verified, "seconds": round(res.seconds, 3),
               "instances": args.instances, "notes": list(res.notes)}
    if prof is not None:
        summary.update(first_solution_s=round(prof.first_solution_time, 4),
                       first_cost=prof.first_cost, final_cost=prof.final_cost,
                       improvements=int(np.sum(np.diff(prof.costs[:prof.stop_step + 1]) < 0)),
                       profile=prof.to_dict())
    if args.out and res.status == "solved":
        title = (f"{spec.name}, running time {cfg.running_time:g} s, T = {cfg.steps}: "
                 f"cost {prof.first_cost:.1f} -> {prof.final_cost:.1f}")
        summary["picture"] = plan_figure(args.out, ws, robot, res, start, goal, title)
    if args.json:
        print(dump_json(summary))
        return 0 if res.status == "solved" else 1
    print(f"map {path}  planner {spec.name} {spec.params}")
    print(f"start {start}  goal {goal}")
    print(f"status {res.status} ({res.stop_reason}); path verified by the exact checker: "
          f"{res.verified}")
    if prof is not None:
        print(f"first solution after {prof.first_solution_time * 1e3:.1f} ms, cost "
              f"{prof.first_cost:.2f}; after {cfg.running_time:g} s: {prof.final_cost:.2f} "
              f"({summary['improvements']} improvements)")
        print("performance profile (every (T/10)-th of the T + 1 decision steps):")
        print("  step   time [s]   best cost")
        for i in list(range(0, prof.steps + 1, max(1, prof.steps // 10))):
            if np.isfinite(prof.costs[i]):
                print(f"  {i:4d}   {prof.times[i]:8.3f}   {prof.costs[i]:9.2f}")
    if "picture" in summary:
        print(f"picture: {summary['picture']}")
    return 0 if res.status == "solved" else 1
