"""`metareason bench map`: the collision structures' cost against the map's size.

For synthetic building (rooms and doors) and scattered-obstacle maps at 0.05 m and a 0.5 m x
0.4 m base, each measured in a fresh process of its own (so the peak resident memory is that
map's): the time to build the C-space map, the time to apply a 1% change
(``CSpaceMap.update``), the bytes of the structures, the process's peak resident memory, the
share of cells decided by clearance alone, and RRT* iterations per second on the map (work
clock, so the same work at any load). Then the log-log slope of time and memory against cells.
The paper's 500 x 500 maps with the L robot are measured in both storage modes (the FFT cube
they use, and band mode) beside each other. :func:`map_node_bench`: the same maps' path through
planner_node (a process over localhost DDS).
"""
from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext, RunConfig
from metareason_ros.core.world.collision import BAND_MODE_STATES, CSpaceMap
from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.offline.bench import maps
from metareason_ros.offline.bench.machine import machine_info
from metareason_ros.offline.generation import distributions
from metareason_ros.testing import harness

BASE = [[-0.25, -0.2], [0.25, -0.2], [0.25, 0.2], [-0.25, 0.2]]


def _child(spec: dict) -> dict:
    """One measurement, in this (fresh) process."""
    # compile (or load from numba's cache) on a small map first: not part of the build time
    warm = maps.building(200, 0.05)
    CSpaceMap.build(warm, Robot(np.array(BASE)), mode=spec["mode"]).update(
        maps.change(warm, 0.01))
    if spec["kind"] == "paper":
        pr = distributions.sample(spec["distribution"], spec["seed"])
        ws, robot = pr.workspace, Robot.l_shape()
        start, goal = pr.start, pr.goal
    else:
        side = int(round(math.sqrt(spec["cells"])))
        ws = getattr(maps, spec["kind"])(side, 0.05, seed=1)
        robot = Robot(np.array(BASE))
        start = goal = None
    rss_map = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    cs = CSpaceMap.build(ws, robot, mode=spec["mode"])
    build_s = time.perf_counter() - t0
    changed = maps.change(ws, 0.01, seed=2)
    t0 = time.perf_counter()
    upd = cs.update(changed)
    update_s = time.perf_counter() - t0
    out = {"cells": int(ws.width * ws.height), "mode": cs.mode, "build_s": build_s,
           "update_1pct_s": update_s,
           "changed_cells": int(np.count_nonzero(changed.occupied != ws.occupied)),
           "structure_bytes": cs.nbytes,
           "decided_by_clearance": (float(np.mean(cs.cmap[1] != 3)) if cs.mode == "band"
                                    else None)}
    del upd
    if spec["plan_time"] > 0:
        out.update(_plan_rate(ws, robot, cs, start, goal, spec["plan_time"]))
    out["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    out["rss_before_build_bytes"] = rss_map * 1024
    return out


def _plan_rate(ws, robot, cs, start, goal, seconds: float) -> dict:
    """RRT* iterations per CPU second of a seeded work-clock run between two free poses."""
    ctx = PlanningContext(ws, robot, cspace=cs)
    if start is None:
        free = np.argwhere(cs.cmap[1] == 0) if cs.mode == "band" else \
            np.argwhere(cs.cube.max(axis=0) == 0)
        rng = np.random.default_rng(0)
        a, b = free[rng.integers(len(free))], free[rng.integers(len(free))]
        start = (ws.origin_x + (a[1] + 0.5) * ws.resolution,
                 ws.origin_y + (a[0] + 0.5) * ws.resolution, 0.0)
        goal = (ws.origin_x + (b[1] + 0.5) * ws.resolution,
                ws.origin_y + (b[0] + 0.5) * ws.resolution, 0.0)
    c0 = time.process_time()
    res = ctx.plan(start, goal, PlannerSpec("RRTstar"),
                   RunConfig(running_time=seconds, steps=10, clock="work", seed=1,
                             phase1_time=max(seconds, 5.0)))
    cpu = time.process_time() - c0
    return {"plan_cpu_s": cpu, "plan_iterations": int(res.iterations),
            "iterations_per_cpu_s": res.iterations / cpu if cpu > 0 else None,
            "plan_status": res.status}


def _measure(spec: dict) -> dict:
    code = ("import json, sys; from metareason_ros.offline.bench.map_bench import _child; "
            "print(json.dumps(_child(json.loads(sys.argv[1]))))")
    proc = subprocess.run([sys.executable, "-c", code, json.dumps(spec)],
                          capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        return {**spec, "error": proc.stderr.strip().splitlines()[-1:] or [str(proc.returncode)]}
    return {**spec, **json.loads(proc.stdout.strip().splitlines()[-1])}


def _slope(rows: list, key: str):
    pts = [(r["cells"], r[key]) for r in rows if r.get(key)]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def map_bench(sizes, kinds, cube_up_to: float, plan_time: float) -> dict:
    """Each ``kinds`` map of ``sizes`` M cells in band mode (and the FFT cube up to
    ``cube_up_to`` M cells), then the paper's maps in both modes, each in a fresh process;
    every measurement is printed to stderr as it comes. The JSON as a dict."""
    t0 = time.monotonic()
    load_start = os.getloadavg()[0]
    synthetic, slopes = [], {}
    for kind in kinds:
        rows = []
        for m in sizes:
            cells = int(m * 1e6)
            rows.append(_measure({"kind": kind, "cells": cells, "mode": "band",
                                  "plan_time": plan_time}))
            if m <= cube_up_to:
                rows.append(_measure({"kind": kind, "cells": cells, "mode": "cube",
                                      "plan_time": plan_time}))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
        synthetic += rows
        band = [r for r in rows if r.get("mode") == "band" and "error" not in r]
        slopes[kind] = {k: _slope(band, k) for k in
                        ("build_s", "update_1pct_s", "structure_bytes", "peak_rss_bytes")}
    paper = []
    for dist, seed in (("two_passages", 5), ("forest", 84)):
        for mode in ("cube", "band"):
            paper.append(_measure({"kind": "paper", "distribution": dist, "seed": seed,
                                   "mode": mode, "plan_time": plan_time}))
            print(json.dumps(paper[-1]), file=sys.stderr, flush=True)
    return {"bench": "map", "machine": machine_info(), "load_average_start": load_start,
            "band_mode_states": BAND_MODE_STATES, "resolution_m": 0.05,
            "footprint_m": BASE, "synthetic": synthetic, "loglog_slopes_band": slopes,
            "paper_maps": paper, "seconds": time.monotonic() - t0}


def _tree_hwm(pid: int) -> dict:
    """Peak resident bytes (VmHWM) of a process and each of its descendants."""
    out = {}
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/status", encoding="utf-8") as f:
                for line in f:
                    if line.startswith("VmHWM:"):
                        out[p] = int(line.split()[1]) * 1024
            with open(f"/proc/{p}/task/{p}/children", encoding="utf-8") as f:
                todo += [int(c) for c in f.read().split()]
        except OSError:
            continue
    return out


def _planning_s(mon, since: float):
    """The planner's own time on the request (its episode's planning_time_s): an answer's
    time beyond it is the map's (waiting for a build, converting the message)."""
    end = mon.wait_for(lambda: mon.last_episode_end(since), 5.0)
    return float(end["planning_time_s"]) if end and "planning_time_s" in end else None


def map_node_bench(sizes, running_time: float) -> dict:
    """The map's path through planner_node: arrival -> first answer, update -> answer, for a
    building map of each of ``sizes`` M cells. The node plans with a fixed seed, so the
    requests differ by the map and the machine, not by the luck of the planner's samples."""
    t_start = time.monotonic()
    load_start = os.getloadavg()[0]
    domain = harness.pick_domain_id()
    harness.use_domain(domain)
    tmp = tempfile.mkdtemp(prefix="metareason_bench_map_")
    rows = []
    for m in sizes:
        side = int(round(math.sqrt(m * 1e6)))
        ws = maps.building(side, 0.05, seed=1)
        room = 8.0
        start = (room / 2, room / 2, 0.0)
        goal = (room * 2.5, room * 1.5, 1.0)  # three rooms away: through doors
        occ = maps.change(ws, 0.01, seed=2).occupied.copy()
        for x, y, _ in (start, goal):  # keep both poses free in the changed map
            r, c = int(y / 0.05), int(x / 0.05)
            occ[r - 20:r + 21, c - 20:c + 21] = False
        changed = Workspace(occ, ws.resolution)
        proc = harness.start_node("planner_node", domain, {
            "footprint": json.dumps(BASE), "running_time": running_time,
            "map_wait_time": 120.0, "seed": 3}, log_path=os.path.join(tmp, f"planner_{m:g}.log"))
        mon = harness.Monitor(domain, record_steps=False)
        row = {"cells": side * side, "running_time": running_time}
        try:
            if not mon.wait_service(120.0):
                row["error"] = "make_plan never appeared"
                rows.append(row)
                continue
            time.sleep(1.0)
            t_pub = time.monotonic()
            mon.publish_map(ws)
            time.sleep(max(0.0, 1.0 - (time.monotonic() - t_pub)))
            # a map of 16 M cells can still be in transit (DDS, deserialisation) 1 s after its
            # publication: the node then answers NO_MAP at once, and the request is repeated
            row["first_no_map_answers"] = 0
            while True:
                t_call = time.monotonic()
                path, _ = mon.call(mon.request(start, goal), timeout=300.0)
                if (path is not None and path.poses) or time.monotonic() - t_pub > 60.0 or \
                        mon.statuses("planner_node: map", t_pub):
                    break
                row["first_no_map_answers"] += 1
                time.sleep(0.2)
            row["first_answer_after_map_s"] = time.monotonic() - t_pub
            row["first_path_poses"] = len(path.poses) if path is not None else None
            row["first_planning_s"] = _planning_s(mon, t_call)
            time.sleep(1.0)
            t_pub = time.monotonic()
            mon.publish_map(changed)
            time.sleep(0.2)
            t_call = time.monotonic()
            path, secs = mon.call(mon.request(start, goal), timeout=300.0)
            row["answer_after_update_s"] = time.monotonic() - t_pub
            row["update_path_poses"] = len(path.poses) if path is not None else None
            row["update_planning_s"] = _planning_s(mon, t_call)
            ready = mon.wait_status("map", "ready", 120.0, since=t_pub)
            row["update_ready_after_s"] = (time.monotonic() - t_pub) if ready else None
            t_call = time.monotonic()
            path, _ = mon.call(mon.request(start, goal), timeout=300.0)
            row["answer_on_updated_map_after_update_s"] = time.monotonic() - t_pub
            row["updated_map_planning_s"] = _planning_s(mon, t_call)
            hwm = _tree_hwm(proc.pid)
            row["peak_rss_bytes_by_process"] = {str(k): v for k, v in hwm.items()}
            row["peak_rss_bytes_total"] = sum(hwm.values())
        finally:
            mon.close()
            row["exit_code"] = harness.stop_node(proc)
        print(json.dumps(row), file=sys.stderr, flush=True)
        rows.append(row)
    return {"bench": "map-node", "machine": machine_info(),
            "load_average_start": load_start, "footprint_m": BASE, "resolution_m": 0.05,
            "runs": rows, "seconds": time.monotonic() - t_start}
