"""`metareason demo`: the main job over ROS 2 - planner and meta-reasoner nodes as processes.

Starts planner_node and metareasoner_node, publishes the map as a transient-local
nav_msgs/OccupancyGrid, calls make_plan, and reports what the meta-reasoner did: planning time
used, the stop step and why, the path length, the normaliser's prediction and the utility; writes
a PNG of the map with the path and of the profile with the stop marked.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import tempfile
import time

import numpy as np

from metareason_ros.core import defaults
from metareason_ros.cli.common import (add_footprint_arg, add_planner_args, dump_json,
                                       robot_from_args)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "demo", help="the main job over ROS 2: planner + meta-reasoner nodes, one plan",
        description="Start planner_node and metareasoner_node as processes (localhost DDS, "
                    "a domain id of their own), publish a map_server map as a transient-local "
                    "OccupancyGrid (default: the bundled two-passage sample), call make_plan "
                    "and print the planning time, the stop step and why, the path length, the "
                    "normaliser's prediction and the utility; write a PNG of the map with the "
                    "path and of the performance profile with the stop marked.")
    p.add_argument("--map", default=None, help="map_server YAML (default: bundled sample)")
    p.add_argument("--start", nargs=3, metavar=("X", "Y", "YAW"), default=None,
                   help="start pose in the map frame (default: the sample's)")
    p.add_argument("--goal", nargs=3, metavar=("X", "Y", "YAW"), default=None,
                   help="goal pose in the map frame (default: the sample's)")
    add_planner_args(p)  # the options every command shares (choices checked alike)
    p.add_argument("--w", type=float, default=defaults.W,
                   help="utility trade-off w in U = w q - (1 - w) t (default: %(default)s)")
    p.add_argument("--policy", default="auto",
                   help="meta-reasoner policy (default: auto = a trained model if one is "
                        "installed, else the built-in 'fraction')")
    p.add_argument("--normaliser", default="auto", help="normaliser (default: auto)")
    p.add_argument("--stop-fraction", type=float, default=0.3,
                   help="the built-in 'fraction' policy stops at this share of the running "
                        "time (default: %(default)s)")
    p.add_argument("--model-dir", default="", help="trained models (default: installed)")
    add_footprint_arg(p, "robot footprint for both nodes, metres, robot frame: x0 y0 x1 y1 ... "
                         "(default: the paper's L shape, what the shipped models learned)")
    p.add_argument("--out", default="metareason_demo.png", help="PNG to write")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--domain-id", type=int, default=None,
                   help="ROS_DOMAIN_ID for the demo's processes (default: a random one in "
                        "30-90, so a robot's own map and planner are never touched)")
    p.add_argument("--timeout", type=float, default=60.0,
                   help="seconds to wait for the nodes to start (default: %(default)s)")
    p.add_argument("--log-dir", default=None, help="keep the nodes' logs here")
    p.set_defaults(func=run)


def _fail(msg: str, procs=(), logs=True) -> int:
    from metareason_ros.testing import harness
    print(f"metareason demo: {msg}", file=sys.stderr)
    if logs:
        for proc in procs:
            text = harness.read_log(proc)
            if text:
                print(f"--- {os.path.basename(proc.log_path)} (last lines) ---\n"
                      + "\n".join(text.splitlines()[-15:]), file=sys.stderr)
    return 2


def run(args) -> int:
    from metareason_ros.core.planning.profile import Profile, quality, utility
    from metareason_ros.testing import harness
    from metareason_ros.cli.plan import load_map_and_poses

    if not (0.0 <= args.w <= 1.0):
        raise ValueError(f"--w: must be in [0, 1], got {args.w}")
    ws, start, goal, map_path = load_map_and_poses(args.map, args.start, args.goal)
    robot = robot_from_args(args)
    for item in args.param:
        if "=" not in item:
            raise ValueError(f"--param: expected KEY=VALUE, got {item!r}")
    if args.clock not in ("wall", "work"):
        raise ValueError(f"--clock: planner_node plans on the wall or work clock, not "
                         f"{args.clock!r}")
    domain = args.domain_id if args.domain_id is not None else harness.pick_domain_id()
    if not (0 <= domain <= 101):
        raise ValueError(f"--domain-id: must be 0..101, got {domain}")
    harness.use_domain(domain)
    log_dir = args.log_dir or tempfile.mkdtemp(prefix="metareason_demo_")
    os.makedirs(log_dir, exist_ok=True)
    planner_params = {"planner": args.planner, "planner_params": " ".join(args.param),
                      "running_time": float(args.running_time), "steps": int(args.steps),
                      "phase1_time": float(args.phase1_time), "clock": args.clock,
                      "seed": -1 if args.seed is None else int(args.seed),
                      "instances": int(args.instances), "guide": args.guide}
    mr_params = {"policy": args.policy, "w": float(args.w), "normaliser": args.normaliser,
                 "stop_fraction": float(args.stop_fraction), "planner": args.planner}
    if args.model_dir:
        mr_params["model_dir"] = args.model_dir
    if args.footprint is not None:
        planner_params["footprint"] = mr_params["footprint"] = robot.flat()
    if not args.json:
        print(f"map {map_path} ({ws.width} x {ws.height} cells of {ws.resolution:g} m); "
              f"{args.planner}, running time {args.running_time:g} s, T = {args.steps}, "
              f"w = {args.w:g}")
        print(f"starting planner_node and metareasoner_node (ROS_DOMAIN_ID={domain}, "
              f"localhost only; logs in {log_dir})")
    procs = [harness.start_node("planner_node", domain, planner_params,
                                log_path=os.path.join(log_dir, "planner_node.log")),
             harness.start_node("metareasoner_node", domain, mr_params,
                                log_path=os.path.join(log_dir, "metareasoner_node.log"))]
    mon = None
    try:
        mon = harness.Monitor(domain, "metareason_demo")
        mon.publish_map(ws)
        deadline = time.monotonic() + args.timeout

        def dead():
            return [p for p in procs if p.poll() is not None]

        def wait(what, pred):
            while time.monotonic() < deadline:
                if dead():
                    return False
                if mon.wait_for(pred, 0.2):
                    return True
            return False

        if not wait("service", lambda: mon.client.service_is_ready()):
            return _fail("planner_node did not offer make_plan"
                         + (" (a node exited at start-up)" if dead() else ""), procs)
        ready = {}
        for key, name, text in (("planner", "planner_node: map", "ready"),
                                ("metareasoner", "metareasoner_node: map", "received")):
            ok = wait(key, lambda n=name, t=text: any(t in s.message for _, s in
                                                      _statuses(mon, n)))
            if not ok:
                return _fail(f"{key} node did not get the map", procs)
            ready[key] = True
        from metareason_ros.nodes import protocol as proto

        # the meta-reasoner's decisions and subscriptions are on the graph
        wait("graph", lambda: mon.node.count_publishers(proto.TOPIC_STOP) >= 1
             and mon.node.count_subscribers(proto.TOPIC_PROFILE) >= 2)
        t_call = time.monotonic()
        path_msg, seconds = mon.call(mon.request(start, goal),
                                     timeout=args.phase1_time + args.running_time + 30)
        if path_msg is None:
            return _fail("make_plan did not answer", procs)
        failure = mon.wait_for(lambda: [s for _, s in mon.statuses("planner_node: make_plan",
                                                                   since=t_call)], 3.0)
        end = mon.wait_for(lambda: mon.last_episode_end(since=t_call), 3.0 if path_msg.poses
                           else 0.5)
        if not path_msg.poses and (end is None or not end.get("first_cost")):
            reason = failure[-1].message if failure else "no reason received on diagnostics"
            print(f"metareason demo: no path: {reason}")
            return 1
        if end is None:
            return _fail("no episode end on metareason/episode", procs)
        eid = end["episode_id"]
        time.sleep(0.2)  # the last profile samples / decisions
        samples = mon.samples(eid)
        decisions = mon.decisions_for(eid)
        mr_status = [s for _, s in _statuses(mon, "metareasoner_node: episode")
                     if _kv(s).get("episode_id") == str(eid)]
        mr_config = [s for _, s in _statuses(mon, "metareasoner_node: config")]
    finally:
        codes = [harness.stop_node(p, signal.SIGINT, timeout=30.0) for p in procs]
        if mon is not None:
            mon.close()
    from metareason_ros.nodes import conversions as conv

    path = conv.path_from_msg(path_msg)
    T = int(end.get("steps") or args.steps)
    costs = np.full(T + 1, np.nan)
    times = np.full(T + 1, np.nan)
    for s in samples:
        if 0 <= s.step <= T:
            costs[s.step], times[s.step] = s.cost, s.time_s
    stop_step = end.get("stop_step")
    predicted = next((d.predicted_optimum for d in decisions
                      if math.isfinite(d.predicted_optimum)), math.nan)
    mr_info = _kv(mr_status[-1]) if mr_status else {}
    cfg_info = _kv(mr_config[-1]) if mr_config else {}
    first_cost = end.get("first_cost", math.nan)
    final_cost = end.get("final_cost", math.nan)
    phase2 = end.get("phase2_time_s", math.nan)
    t_norm = min(1.0, phase2 / args.running_time) if math.isfinite(phase2) else math.nan
    q = float(quality(np.array([final_cost]), first_cost, predicted, None)[0]) \
        if math.isfinite(predicted) and math.isfinite(final_cost) else math.nan
    u = float(utility(q, t_norm, args.w)) if math.isfinite(q) and math.isfinite(t_norm) \
        else math.nan
    reason = end.get("stop_reason", "?")
    why = {"metareasoner": f"the meta-reasoner's policy '{mr_info.get('policy', '?')}' "
                           f"decided stop at step {end.get('decision_step')}",
           "running_time": "no stop decision: planned to the full running time",
           "phase1_timeout": f"no path within the phase-1 limit ({args.phase1_time:g} s)",
           }.get(reason, reason)
    summary = {
        "map": map_path, "planner": args.planner, "start": start, "goal": goal, "w": args.w,
        "domain_id": domain, "status": end.get("status"), "stop_reason": reason,
        "stop_step": stop_step, "decision_step": end.get("decision_step"), "steps": T,
        "first_solution_s": end.get("first_solution_s"), "phase2_time_s": phase2,
        "planning_time_s": end.get("planning_time_s"), "service_seconds": round(seconds, 4),
        "running_time": args.running_time, "first_cost": first_cost, "final_cost": final_cost,
        "path_poses": len(path), "path_length_m": conv.path_length(path),
        "policy": mr_info.get("policy") or cfg_info.get("policy"),
        "policy_note": mr_info.get("policy_note") or cfg_info.get("policy_note", ""),
        "normaliser": cfg_info.get("normaliser"),
        "normaliser_method": mr_info.get("normaliser_method"),
        "normaliser_note": cfg_info.get("normaliser_note", ""),
        "predicted_optimum": predicted, "q": q, "t": t_norm, "utility": u,
        "profile_samples": len(samples), "decisions": len(decisions),
        "profile_steps": [s.step for s in samples], "node_exit_codes": codes,
    }
    if len(path) and args.out:
        prof = Profile(costs, times, args.running_time, end.get("first_solution_s", math.nan),
                       int(stop_step) if stop_step is not None else T, args.planner)

        class _Result:
            pass

        res = _Result()
        res.path, res.profile = path, prof
        title = (f"{args.planner} over ROS 2, w = {args.w:g}: stop at step {stop_step}/{T} "
                 f"({reason}), cost {first_cost:.1f} -> {final_cost:.1f}, U = {u:.3f}")
        from metareason_ros.offline.plotting import plan_figure

        summary["picture"] = plan_figure(args.out, ws, robot, res, start, goal, title,
                                         stop_step=int(stop_step) if stop_step is not None
                                         else None)
    if args.json:
        print(dump_json({k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                         for k, v in summary.items()}))
    else:
        _print(summary, args, why, failure)
    if any(c not in (0, None) for c in codes) or None in codes:
        print(f"metareason demo: warning: node exit codes {codes} (logs in {log_dir})",
              file=sys.stderr)
    return 0 if len(path) else 1


def _statuses(mon, name):
    return mon.statuses(name)


def _kv(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def _print(s: dict, args, why: str, failure) -> None:
    def f(v, spec=".3f"):
        return format(v, spec) if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"

    print(f"policy: {s['policy']}" + (f"  ({s['policy_note']})" if s["policy_note"] else ""))
    method = s["normaliser_method"]
    print(f"normaliser: {s['normaliser']}"
          + (f" -> {method}" if method and method != s["normaliser"] else "")
          + (f"  ({s['normaliser_note']})" if s["normaliser_note"] else ""))
    if not s["path_poses"]:
        msg = failure[-1].message if failure else s["stop_reason"]
        print(f"no path: {msg}")
        return
    print(f"first solution after {f(s['first_solution_s'])} s, cost {f(s['first_cost'], '.2f')}")
    print(f"stop step {s['stop_step']} of {s['steps']} ({s['stop_reason']}): {why}")
    print(f"planning time used: {f(s['planning_time_s'])} s (phase 2: {f(s['phase2_time_s'])} "
          f"of {args.running_time:g} s, t = {f(s['t'])}); make_plan answered after "
          f"{f(s['service_seconds'])} s")
    print(f"path: {s['path_poses']} poses, {f(s['path_length_m'], '.1f')} m; cost "
          f"{f(s['first_cost'], '.2f')} -> {f(s['final_cost'], '.2f')} (m + 0.5 rad)")
    print(f"normaliser's predicted optimum: {f(s['predicted_optimum'], '.2f')}")
    print(f"utility: q = {f(s['q'])}, t = {f(s['t'])}, U = w q - (1 - w) t = "
          f"{args.w:g} x {f(s['q'])} - {1 - args.w:g} x {f(s['t'])} = {f(s['utility'])}")
    print(f"profile: {s['profile_samples']} samples on metareason/profile, "
          f"{s['decisions']} decisions on metareason/stop")
    if s.get("picture"):
        print(f"picture: {s['picture']}")
