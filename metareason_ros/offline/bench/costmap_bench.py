"""`metareason bench costmap`: answer latency while Nav2's global costmap is republished.

planner_node and metareasoner_node run as processes (localhost DDS, a domain of their own) with
``map_kind: costmap``, their ``map`` remapped onto ``global_costmap/costmap`` and subscribed as
Nav2 Jazzy publishes it; :func:`scenario` publishes there a Nav2-inflated costmap
(testing/nav2_costmap.py) of a rooms-and-doors building with an obstacle that moves on every
message, and sends ComputePathToPose goals between neighbouring rooms one after another (what is
measured: ``metareason bench costmap --help``).
"""
from __future__ import annotations

import os
import signal
import tempfile
import time

import numpy as np

from metareason_ros.offline.bench.machine import machine_info
from metareason_ros.testing import harness
from metareason_ros.testing import nav2_costmap
from metareason_ros.nodes import protocol as proto

FOOTPRINT = "[[0.25, 0.2], [0.25, -0.2], [-0.25, -0.2], [-0.25, 0.2]]"
INSCRIBED, INFLATION, SCALING = 0.2, 0.55, 3.0  # Nav2's defaults for such a robot
TOPIC = "global_costmap/costmap"


def scenario(cells: int, episodes: int, running_time: float, steps: int, rate: float,
             planner: str, domain: int, tmp: str, min_seconds: float = 0.0,
             static_episodes: int = 0) -> dict:
    """Run the stack; ``static_episodes`` goals on the first costmap alone (a baseline on the
    same machine, at the same time), then the republisher and ``episodes`` goals (and more until
    ``min_seconds`` have passed); the measurements as a dict."""
    ws, centres = nav2_costmap.rooms_map(cells)
    room = 10.0
    moving = [(cx + room / 4 * dx, cy + room / 4) for cx, cy in centres[:4]
              for dx in (-1, 1)]  # obstacle spots beside the route, never on a pose
    msgs = [nav2_costmap.costmap_msg(nav2_costmap.with_box(ws, x, y, 0.3), INSCRIBED,
                                     INFLATION, SCALING) for x, y in moving]
    shared = {"footprint": FOOTPRINT, "map_kind": "costmap", "allow_unknown": True}
    remaps = {proto.TOPIC_MAP: TOPIC}
    harness.use_domain(domain)
    procs = [
        harness.start_node("planner_node", domain, {
            **shared, "planner": planner, "running_time": running_time, "steps": steps,
            "phase1_time": 10.0, "map_wait_time": 120.0},
            log_path=os.path.join(tmp, "planner_node.log"), remaps=remaps),
        harness.start_node("metareasoner_node", domain, shared,
                           log_path=os.path.join(tmp, "metareasoner_node.log"), remaps=remaps),
    ]
    pairs = [(centres[i], centres[i + 1]) for i in range(len(centres) - 1)
             if abs(centres[i][0] - centres[i + 1][0]) < 1e-9]  # rooms side by side
    mon = repub = None
    out = {}
    try:
        mon = harness.Monitor(domain, "metareason_bench_costmap", record_steps=False)
        pub = mon.node.create_publisher(type(msgs[0]), TOPIC, proto.MAP_QOS)
        if not mon.action_client().wait_for_server(timeout_sec=120.0):
            raise RuntimeError("planner_node offered no action\n" +
                               harness.read_log(procs[0])[-2000:])
        t0 = time.monotonic()
        msgs[0].header.stamp = mon.node.get_clock().now().to_msg()
        pub.publish(msgs[0])  # transient local: taken whenever the nodes match
        st = mon.wait_status("planner_node: map", "ready", 300.0, since=t0)
        if st is None:
            raise RuntimeError("the first costmap was never built\n" +
                               harness.read_log(procs[0])[-2000:])
        out["first_ready_s"] = round(time.monotonic() - t0, 3)
        out["first_build_s"] = float(dict((kv.key, kv.value) for kv in st.values)["build_s"])
        if mon.wait_status("metareasoner_node: map", "received", 300.0, since=t0) is None:
            raise RuntimeError("the meta-reasoner never took the costmap\n" +
                               harness.read_log(procs[1])[-2000:])
        out["metareasoner_ready_s"] = round(time.monotonic() - t0, 3)
        static = _goals(mon, pairs, 0, static_episodes, 0.0, running_time)
        t_goals = time.monotonic()
        repub = nav2_costmap.CostmapRepublisher(mon.node, pub, msgs, rate)
        updating = _goals(mon, pairs, static_episodes, episodes, min_seconds, running_time)
        out["maps_built_during_goals"] = sum(
            1 for _, s in mon.statuses("planner_node: map", t_goals)
            if s.message.startswith("ready:") and "unchanged" not in s.message)
        out["goals_s"] = round(time.monotonic() - t_goals, 3)
        out["maps_published"] = repub.published
    finally:
        if repub is not None:
            repub.close()
        exits = [harness.stop_node(p, signal.SIGINT) for p in procs]
        if mon is not None:
            mon.close()
    log = harness.read_log(procs[0])
    out.update({
        "cells": ws.width * ws.height, "map": f"{ws.width}x{ws.height}@{ws.resolution:g}",
        "rate_hz": rate, "planner": planner, "running_time": running_time, "steps": steps,
        **_summary(updating, ""), **(_summary(static, "static_") if static_episodes else {}),
        "requests_that_waited_for_a_map": log.count("for the first map to be built"),
        "node_exit_codes": exits,
    })
    out["targets"] = {"answer_s_p95<=running_time+0.5": (
        out["answer_s_p95"] is not None and out["answer_s_p95"] <= running_time + 0.5)}
    return out


def _goals(mon, pairs, first: int, n: int, min_seconds: float, running_time: float) -> dict:
    """ComputePathToPose goals between neighbouring rooms, one after another: their codes,
    answer times and overheads (answer time minus the episode's own planning time)."""
    codes, answers, overheads = [], [], []
    t0 = time.monotonic()
    k = 0
    while k < n or time.monotonic() < t0 + min_seconds:
        (ax, ay), (bx, by) = pairs[(first + k) % len(pairs)]
        k += 1
        t_send = time.monotonic()
        result, _ = mon.compute_path((ax, ay, 0.0), (bx, by, np.pi / 2),
                                     timeout=running_time + 120.0)
        t_answer = time.monotonic()
        if result is None:
            codes.append(None)
            continue
        codes.append(int(result.error_code))
        answers.append(t_answer - t_send)
        end = mon.wait_for(lambda: mon.last_episode_end(t_send), 5.0)
        if end is not None and np.isfinite(end.get("planning_time_s", np.nan)):
            overheads.append(answers[-1] - end["planning_time_s"])
    return {"codes": codes, "answers": answers, "overheads": overheads}


def _summary(g: dict, prefix: str) -> dict:
    a, o = g["answers"], g["overheads"]
    return {f"{prefix}episodes": len(g["codes"]), f"{prefix}error_codes": g["codes"],
            f"{prefix}answer_s_p50": _pct(a, 50), f"{prefix}answer_s_p95": _pct(a, 95),
            f"{prefix}answer_s_max": round(max(a), 3) if a else None,
            f"{prefix}overhead_s_p50": _pct(o, 50),
            f"{prefix}overhead_s_max": round(max(o), 3) if o else None,
            f"{prefix}answer_s": [round(x, 3) for x in a],
            f"{prefix}overhead_s": [round(x, 3) for x in o]}


def _pct(values, q):
    return round(float(np.percentile(values, q)), 3) if len(values) else None


def costmap_bench(cells: int, episodes: int, static_episodes: int, running_time: float,
                  steps: int, rate: float, planner: str, domain_id: int | None = None) -> dict:
    """:func:`scenario` in a fresh log directory, with the machine and its load around it; a
    RuntimeError says what did not come up."""
    t_start = time.monotonic()
    domain = domain_id if domain_id is not None else harness.pick_domain_id()
    tmp = tempfile.mkdtemp(prefix="metareason_bench_costmap_")
    load_before = os.getloadavg()
    res = scenario(cells, episodes, running_time, steps, rate, planner, domain, tmp,
                   static_episodes=static_episodes)
    return {"bench": "costmap", "machine": machine_info(), "domain_id": domain,
            "load_average_1min": [round(load_before[0], 2), round(os.getloadavg()[0], 2)],
            **res, "logs": tmp, "bench_seconds": round(time.monotonic() - t_start, 1)}
