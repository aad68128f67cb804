"""Long routes through doors: first-solution success, time to it, final cost and budget overrun
per planner, with and without guided sampling, on building maps of several sizes.

Maps are bench/maps.py's ``building`` (8 m rooms, 1.2 m doors, 0.15 m walls) at 0.05 m, a
0.5 x 0.4 m base. Routes are seeded start/goal pairs, both poses collision-free, with a
straight-line distance drawn uniformly in [10, 140] m (capped by the map's size). Each planner
runs each route in process with ``phase1_time`` and ``running_time`` (wall clock: what a robot
waits), once plain and once guided. References per route: the length of the relaxed 2D route
(8-connected over the cells the robot fits at some yaw, coarsened to about 1 M cells: a scale,
not a bound, since its octile moves can be longer than a straight stretch) and the best final
cost any run reached on that route. The
project's lattice optimum is not computed here: its cube would hold 64 bytes a cell (1 GB at
16 M cells). ``node=True`` also sends the routes through planner_node (a process over DDS,
make_plan) with the node's defaults (``guide: auto``, RRT*) once the node has built the map,
and records answer times.
"""
from __future__ import annotations

import math
import os
import statistics
import tempfile
import time

import numpy as np

from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext, RunConfig
from metareason_ros.core.progress import progress
from metareason_ros.core.world.robot import Robot
from metareason_ros.offline.bench.machine import machine_info
from metareason_ros.offline.bench.maps import building

BASE = np.array([[-0.25, -0.2], [0.25, -0.2], [0.25, 0.2], [-0.25, 0.2]])
PLANNERS = ("RRTstar", "InformedRRTstar", "PRMstar", "LazyPRMstar", "BITstar")
SIZES_M = (1.0, 4.0, 16.0)
RES = 0.05


def routes_on(ctx: PlanningContext, n: int, seed: int, lo: float = 10.0,
              hi: float = 140.0) -> list:
    """``n`` seeded (start, goal, straight-line distance, relaxed route length) with both poses
    free, a relaxed route between them, and the distance uniform in [lo, min(hi, 0.9 x the
    map's diagonal)]."""
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = ctx.workspace.bounds
    hi = min(hi, 0.9 * math.hypot(xmax - xmin, ymax - ymin))
    out, tries = [], 0
    while len(out) < n and tries < 100_000:
        tries += 1
        want = rng.uniform(lo, hi)
        a = rng.uniform((xmin + 0.5, ymin + 0.5), (xmax - 0.5, ymax - 0.5))
        ang = rng.uniform(-math.pi, math.pi)
        b = a + want * np.array([math.cos(ang), math.sin(ang)])
        if not (xmin + 0.5 < b[0] < xmax - 0.5 and ymin + 0.5 < b[1] < ymax - 0.5):
            continue
        start = (float(a[0]), float(a[1]), float(rng.uniform(-math.pi, math.pi)))
        goal = (float(b[0]), float(b[1]), float(rng.uniform(-math.pi, math.pi)))
        try:
            ctx.check_pose(start, "start")
            ctx.check_pose(goal, "goal")
        except ValueError:
            continue
        pts = ctx.route(start, goal, 1.0)
        if pts is None:  # walled in: no path can exist
            continue
        out.append((start, goal, float(want), float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))))
    return out


def _median(v):
    v = [x for x in v if x is not None and math.isfinite(x)]
    return statistics.median(v) if v else None


def _p95(v):
    v = sorted(x for x in v if x is not None and math.isfinite(x))
    return v[min(len(v) - 1, int(math.ceil(0.95 * len(v))) - 1)] if v else None


def _summary(runs: list, budget: float) -> dict:
    solved = [r for r in runs if r["solved"]]
    return {"routes": len(runs), "first_solutions": len(solved),
            "first_solution_s_median": _median([r["first_solution_s"] for r in solved]),
            "final_over_relaxed_route_median": _median([r["cost"] / r["relaxed_route_m"]
                                                        for r in solved]),
            "final_over_best_known_median": _median([r["cost"] / r["best_known"]
                                                     for r in solved]),
            "wall_over_budget_p95_s": _p95([r["wall_s"] - budget for r in runs]),
            "cpu_per_wall_median": _median([r["cpu_s"] / r["wall_s"] for r in runs
                                            if r["wall_s"] > 0])}


def _plan_one(ctx, planner, start, goal, cfg) -> dict:
    c0, t0 = time.process_time(), time.monotonic()
    res = ctx.plan(start, goal, PlannerSpec(planner), cfg)
    wall, cpu = time.monotonic() - t0, time.process_time() - c0
    prof = res.profile
    first = prof.first_solution_time if prof is not None else math.nan
    return {"solved": res.status == "solved", "stop_reason": res.stop_reason,
            "first_solution_s": float(first) if math.isfinite(first) else None,
            "cost": float(res.cost) if math.isfinite(res.cost) else None,
            "wall_s": round(wall, 3), "cpu_s": round(cpu, 3)}


def routes_bench(sizes=SIZES_M, planners=PLANNERS, routes: int = 20, seed: int = 1,
                 phase1_time: float = 2.0, running_time: float = 1.0,
                 guides=("off", "on"), node_sizes=(), show_progress: bool = True) -> dict:
    """The benchmark (module docstring); a JSON-ready dict with every run and summaries per
    (size, planner, guide)."""
    robot = Robot(BASE)
    budget = phase1_time + running_time
    out = {"machine": machine_info(), "robot": BASE.tolist(), "resolution_m": RES,
           "phase1_time_s": phase1_time, "running_time_s": running_time, "seed": seed,
           "maps": {}}
    for size in sizes:
        side = int(round(math.sqrt(size * 1e6)))
        ws = building(side, RES, door_m=1.2, seed=seed)
        t0 = time.monotonic()
        ctx = PlanningContext(ws, robot)
        ctx.cspace.passable()
        build_s = time.monotonic() - t0
        found = routes_on(ctx, routes, seed)
        pairs = [(s, g, d) for s, g, d, _ in found]
        relaxed = [length for *_, length in found]
        runs = {}
        total = len(planners) * len(guides) * len(pairs)
        bar = progress(total=total, desc=f"routes {size:g} M cells", enabled=show_progress)
        for planner in planners:
            for guide in guides:
                key = f"{planner}/{guide}"
                runs[key] = []
                for i, (start, goal, dist) in enumerate(pairs):
                    cfg = RunConfig(running_time=running_time, phase1_time=phase1_time,
                                    seed=seed + i, guide=guide == "on", exact_goal=True)
                    r = _plan_one(ctx, planner, start, goal, cfg)
                    r.update(route=i, straight_m=round(dist, 2), relaxed_route_m=relaxed[i])
                    runs[key].append(r)
                    bar.update(1)
        bar.close()
        for i in range(len(pairs)):  # the best final cost any run reached on each route
            best = min((r[i]["cost"] for r in runs.values() if r[i]["cost"] is not None),
                       default=math.inf)
            for r in runs.values():
                r[i]["best_known"] = best
        entry = {"cells": ws.width * ws.height, "side_m": round(ws.size_m[0], 2),
                 "structures_build_s": round(build_s, 3),
                 "routes": [{"start": s, "goal": g, "straight_m": round(d, 2),
                             "relaxed_route_m": lo} for (s, g, d), lo in zip(pairs, relaxed)],
                 "summary": {k: _summary(v, budget) for k, v in runs.items()}, "runs": runs}
        if size in node_sizes:
            entry["node"] = _through_node(ws, pairs, phase1_time, running_time)
        out["maps"][f"{size:g}M"] = entry
    return out


def _through_node(ws, pairs, phase1_time: float, running_time: float) -> dict:
    """The routes through planner_node (make_plan, the node's defaults: guide auto, RRT*):
    answer time of each request, from sending it to the response."""
    from metareason_ros.testing import harness  # ROS: only where a ROS context is made

    domain = harness.pick_domain_id(30, 90)
    tmp = tempfile.mkdtemp(prefix="bench_routes_")
    proc = harness.start_node("planner_node", domain, {
        "footprint": BASE.ravel().tolist(), "running_time": running_time,
        "phase1_time": phase1_time, "map_wait_time": 300.0},
        log_path=os.path.join(tmp, "planner.log"))
    mon = harness.Monitor(domain, "bench_routes")
    answers = []
    try:
        assert mon.wait_service(120.0), harness.read_log(proc)
        t_map = time.monotonic()
        mon.publish_map(ws)
        # a 16 M-cell message takes seconds to arrive and to build: requests are sent once the
        # node has built it (a request before the map arrives is NO_MAP)
        assert mon.wait_for(lambda: any(st.message.startswith("ready")
                                        for _, st in mon.statuses("planner_node: map", t_map)),
                            300.0), harness.read_log(proc)
        map_ready_s = time.monotonic() - t_map
        for start, goal, _ in pairs:
            path, seconds = mon.call(mon.request(start, goal),
                                     timeout=phase1_time + running_time + 300)
            answers.append({"answer_s": round(seconds, 3),
                            "solved": bool(path is not None and path.poses)})
    finally:
        code = harness.stop_node(proc)
        mon.close()
    budget = phase1_time + running_time
    return {"answers": answers, "exit_code": code, "solved": sum(a["solved"] for a in answers),
            "map_ready_s": round(map_ready_s, 2),
            "answer_s_median": _median([a["answer_s"] for a in answers]),
            "answer_over_budget_p95_s": _p95([a["answer_s"] - budget for a in answers])}
