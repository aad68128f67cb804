"""`metareason bench ros`: decision latency over ROS 2 between the two node processes.

planner_node and metareasoner_node run as processes (localhost DDS, a domain of their own) on
the two-passage sample map; the planner writes per-step timings (``timing_log`` parameter),
read back here: the decision round trip, stop-to-response time and the share of profile steps
published on time, beside the same share for the planning core alone in this process (what is
measured: ``metareason bench ros --help``). The meta-reasoner uses the built-in ``fraction``
policy, so every episode has both continue decisions and one stop.
"""
from __future__ import annotations

import json
import math
import os
import signal
import statistics
import tempfile
import time

import numpy as np
import yaml

from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext, RunConfig
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.data import SAMPLE_MAP
from metareason_ros.offline.bench.machine import machine_info
from metareason_ros.testing import harness


class NodesDidNotComeUp(RuntimeError):
    """The nodes never offered make_plan or took the map; ``logs``: the tail of each one's."""

    def __init__(self, logs):
        super().__init__("the nodes did not come up")
        self.logs = logs


def _pct(values, q):
    return round(float(np.percentile(values, q)), 3) if len(values) else None


def ros_bench(episodes: int, running_time: float, steps: int, planner: str,
              stop_fraction: float, core_episodes: int, domain_id: int | None = None) -> dict:
    """``episodes`` requests through the nodes, then ``core_episodes`` core-only runs (0: none);
    the JSON as a dict. Raises NodesDidNotComeUp."""
    t_start = time.monotonic()
    ws = Workspace.from_yaml(SAMPLE_MAP)
    with open(SAMPLE_MAP, encoding="utf-8") as f:
        meta = yaml.safe_load(f)
    start, goal = tuple(meta["start"]), tuple(meta["goal"])
    domain = domain_id if domain_id is not None else harness.pick_domain_id()
    harness.use_domain(domain)
    tmp = tempfile.mkdtemp(prefix="metareason_bench_ros_")
    timing = os.path.join(tmp, "timing.jsonl")
    load_before = os.getloadavg()
    procs = [
        harness.start_node("planner_node", domain, {
            "planner": planner, "running_time": running_time, "steps": steps,
            "timing_log": timing}, log_path=os.path.join(tmp, "planner_node.log")),
        harness.start_node("metareasoner_node", domain, {
            "policy": "fraction", "stop_fraction": stop_fraction,
            "planner": planner}, log_path=os.path.join(tmp, "metareasoner_node.log")),
    ]
    mon = None
    service_s = []
    try:
        mon = harness.Monitor(domain, "metareason_bench", record_steps=False)
        mon.publish_map(ws)
        ok = (mon.wait_service(60)
              and mon.wait_status("planner_node: map", "ready", 60) is not None
              and mon.wait_status("metareasoner_node: map", "received", 60) is not None)
        if not ok:
            raise NodesDidNotComeUp([harness.read_log(p)[-2000:] for p in procs])
        time.sleep(0.5)
        for _ in range(episodes):
            path, seconds = mon.call(mon.request(start, goal), timeout=running_time + 60)
            if path is not None and path.poses:
                service_s.append(seconds)
        time.sleep(0.5)  # the timing log is written by a thread after each answer
    finally:
        codes = [harness.stop_node(p, signal.SIGINT) for p in procs]
        if mon is not None:
            mon.close()
    records = []
    if os.path.exists(timing):
        with open(timing, encoding="utf-8") as f:
            records = [json.loads(line) for line in f if line.strip()]
    rtt, late, s2r, lag, answered, published = [], [], [], [], 0, 0
    for r in records:
        period = r["running_time"] / r["steps"]
        late += [x / (period * 1e3) for x in r["lateness_ms"]]
        got = [x for x in r["rtt_ms"] if x is not None]
        rtt += got
        answered += len(got)
        published += r["published"]
        if r["stop_to_response_ms"] is not None:
            s2r.append(r["stop_to_response_ms"])
        if r["decision_step"] is not None and r["stop_step"] is not None:
            lag.append(r["stop_step"] - r["decision_step"])
    core_late = (_core_baseline(ws, start, goal, planner, running_time, steps, core_episodes)
                 if core_episodes > 0 else [])
    out = {
        "bench": "ros", "machine": machine_info(), "domain_id": domain,
        "load_average_1min": [round(load_before[0], 2), round(os.getloadavg()[0], 2)],
        "planner": planner, "running_time": running_time, "steps": steps,
        "episodes": len(records), "policy": f"fraction {stop_fraction:g}",
        "decision_round_trip_ms_p50": _pct(rtt, 50),
        "decision_round_trip_ms_p99": _pct(rtt, 99),
        "decision_round_trip_ms_max": round(max(rtt), 3) if rtt else None,
        "stop_to_response_ms_p50": _pct(s2r, 50),
        "stop_to_response_ms_p99": _pct(s2r, 99),
        "steps_on_time": round(float(np.mean(np.asarray(late) <= 0.2)), 4) if late else None,
        "steps_on_time_core_only": (round(float(np.mean(np.asarray(core_late) <= 0.2)), 4)
                                    if core_late else None),
        "decisions_answered": round(answered / published, 4) if published else None,
        "stop_lag_steps_mean": round(statistics.mean(lag), 2) if lag else None,
        "service_seconds_p50": _pct(service_s, 50),
        "node_exit_codes": codes,
    }
    out["targets"] = {
        "decision_round_trip_ms_p99<=10": (out["decision_round_trip_ms_p99"] is not None
                                           and out["decision_round_trip_ms_p99"] <= 10.0),
        "steps_on_time>=0.95": (out["steps_on_time"] is not None
                                and out["steps_on_time"] >= 0.95)}
    out["bench_seconds"] = round(time.monotonic() - t_start, 1)
    return out


def _core_baseline(ws, start, goal, planner: str, running_time: float, steps: int,
                   episodes: int) -> list:
    """Lateness / period of each step for the core alone (this process, no ROS)."""
    ctx = PlanningContext(ws)
    period = running_time / steps
    late = []
    for k in range(episodes):
        first = {}
        pub = []

        def on_first(cost):
            first["t"] = time.monotonic()

        def on_sample(i, t, cost):
            pub.append((time.monotonic() - (first["t"] + i * period)) / period)
            return False

        ctx.plan(start, goal, PlannerSpec(planner),
                 RunConfig(running_time=running_time, steps=steps),
                 on_sample=on_sample, on_first_solution=on_first)
        late += pub
    return [x for x in late if math.isfinite(x)]
