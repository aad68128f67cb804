"""`metareason bench instances`: one and k planner instances through the nodes, wall clock.

planner_node (``instances: k``, steady clock) and metareasoner_node (shipped models) run as
processes over localhost DDS on the bundled sample map; the same request (the sample's start
and goal) is answered ``requests`` times per k, in alternating blocks of k so that a change in
the machine's load falls on each k alike. Per request: the path cost at the stop, the planning
time, the stop step, the meta-reasoner's predicted optimum, the utility U = w q - (1 - w) t as
``metareason demo`` computes it, and the CPU seconds the planning workers used.
"""
from __future__ import annotations

import math
import os
import signal
import statistics
import tempfile
import time

import numpy as np
import yaml

from metareason_ros.core.planning.profile import quality, utility
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.data import SAMPLE_MAP
from metareason_ros.offline.bench.machine import machine_info
from metareason_ros.testing import harness
from metareason_ros.nodes import protocol as proto


def _cpu(pids) -> float:
    total = 0.0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat", encoding="utf-8") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except OSError:
            pass
    return total


def _children(pid: int) -> list:
    try:
        with open(f"/proc/{pid}/task/{pid}/children", encoding="utf-8") as f:
            return [int(c) for c in f.read().split()]
    except OSError:
        return []


def _block(k: int, n: int, planner: str, policy: str, w: float, running_time: float, ws, start,
           goal, domain, log_dir) -> list:
    procs = [harness.start_node("planner_node", domain, {
                 "planner": planner, "running_time": running_time,
                 "instances": k, "clock": "wall"},
                 log_path=os.path.join(log_dir, f"planner_k{k}.log")),
             harness.start_node("metareasoner_node", domain, {
                 "policy": policy, "w": w, "planner": planner},
                 log_path=os.path.join(log_dir, f"metareasoner_k{k}.log"))]
    mon = harness.Monitor(domain, f"bench_instances_k{k}", record_steps=True)
    rows = []
    try:
        mon.publish_map(ws)
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not (
                mon.client.service_is_ready()
                and any("ready" in s.message for _, s in mon.statuses("planner_node: map"))
                and any("received" in s.message for _, s in
                        mon.statuses("metareasoner_node: map"))
                and mon.node.count_publishers(proto.TOPIC_STOP) >= 1):
            time.sleep(0.1)
        workers = _children(procs[0].pid)
        for _ in range(n):
            t_call = time.monotonic()
            cpu0 = _cpu(workers)
            path, seconds = mon.call(mon.request(start, goal), timeout=60.0)
            cpu1 = _cpu(workers)
            end = mon.wait_for(lambda: mon.last_episode_end(since=t_call), 5.0) or {}
            time.sleep(0.1)
            dec = mon.decisions_for(end.get("episode_id", -1))
            predicted = next((d.predicted_optimum for d in dec
                              if math.isfinite(d.predicted_optimum)), math.nan)
            first, final = end.get("first_cost", math.nan), end.get("final_cost", math.nan)
            phase2 = end.get("phase2_time_s", math.nan)
            t = min(1.0, phase2 / running_time) if math.isfinite(phase2) else math.nan
            q = float(quality(np.array([final]), first, predicted, None)[0]) \
                if math.isfinite(predicted) and math.isfinite(final) else math.nan
            rows.append({"k": k, "solved": bool(path is not None and path.poses),
                         "final_cost": final, "first_cost": first,
                         "first_solution_s": end.get("first_solution_s"),
                         "planning_time_s": end.get("planning_time_s"), "phase2_time_s": phase2,
                         "stop_step": end.get("stop_step"), "stop_reason": end.get("stop_reason"),
                         "predicted_optimum": predicted, "q": q, "t": t,
                         "U": float(utility(q, t, w)) if math.isfinite(q + t) else None,
                         "answer_s": seconds, "worker_cpu_s": cpu1 - cpu0})
    finally:
        mon.close()
        for p in procs:
            harness.stop_node(p, signal.SIGINT, timeout=30.0)
    return rows


def _mean(rows, key):
    vals = [r[key] for r in rows if r.get(key) is not None and math.isfinite(r[key])]
    return statistics.fmean(vals) if vals else None


def instances_bench(ks, requests: int, blocks: int, planner: str, policy: str, w: float,
                    running_time: float) -> dict:
    """``requests`` requests per k of ``ks`` in ``blocks`` alternating blocks: per-k means and
    every request, as a JSON-ready dict."""
    t0 = time.monotonic()
    load_start = os.getloadavg()
    ws = Workspace.from_yaml(SAMPLE_MAP)
    with open(SAMPLE_MAP, encoding="utf-8") as f:
        meta = yaml.safe_load(f)
    start, goal = tuple(meta["start"]), tuple(meta["goal"])
    domain = harness.pick_domain_id()
    harness.use_domain(domain)
    log_dir = tempfile.mkdtemp(prefix="metareason_bench_instances_")
    per_block = max(1, requests // blocks)
    rows = []
    for _ in range(blocks):
        for k in ks:
            rows += _block(k, per_block, planner, policy, w, running_time, ws, start, goal,
                           domain, log_dir)
    summary = {}
    for k in ks:
        rk = [r for r in rows if r["k"] == k]
        summary[str(k)] = {
            "requests": len(rk), "solved": sum(r["solved"] for r in rk),
            **{f"mean_{key}": _mean(rk, key) for key in (
                "U", "q", "t", "final_cost", "first_solution_s", "planning_time_s",
                "answer_s", "worker_cpu_s")},
            "worker_cpu_per_planning_s": (_mean(rk, "worker_cpu_s") / _mean(rk, "answer_s")
                                          if _mean(rk, "answer_s") else None)}
    return {"bench": "instances", "machine": machine_info(), "load_average_start":
            load_start, "load_average_end": os.getloadavg(), "planner": planner,
            "policy": policy, "w": w, "running_time": running_time,
            "map": os.path.basename(SAMPLE_MAP), "start": start, "goal": goal,
            "summary": summary, "requests": rows, "seconds": time.monotonic() - t0}
