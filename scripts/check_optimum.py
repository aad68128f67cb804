"""The lattice optimum against long sampling runs, per distribution (resumable JSON report).

    .venv/bin/python scripts/check_optimum.py --per-env 10 --time 20 \
        --planners BITstar RRTstar --out reports/optimum_check.json

For workspaces drawn evenly from each published dataset (and the bundled sample map with its
demo start and goal), runs each planner for --time seconds of the work clock (seeded) and
compares the best of those long runs with the lattice optimum (core/optimum.py) computed here.
"at least as good" means lattice <= long-run best x 1.005. Finished entries are kept in --out,
so a rerun resumes; the summary is rewritten after every workspace.
"""
import argparse
import json
import math
import os
import statistics
import time

import numpy as np

from metareason_ros.core.data.datasets import dataset_robot, load_dataset
from metareason_ros.core.optimum.lattice import lattice_optimum
from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext, RunConfig

ENVS = ("two_passages", "forest", "maze", "bugtrap", "rooms")


def _problems(data_dir, per_env):
    from metareason_ros.core.world.workspace import Workspace
    from metareason_ros.data import SAMPLE_MAP
    import yaml

    with open(SAMPLE_MAP, encoding="utf-8") as f:
        meta = yaml.safe_load(f)
    yield "sample_map", 0, Workspace.from_yaml(SAMPLE_MAP), meta["start"], meta["goal"], None
    for env in ENVS:
        ds = load_dataset(os.path.join(data_dir, env))
        ids = sorted(ds.workspaces)
        pick = [ids[i] for i in np.linspace(0, len(ids) - 1, per_env).round().astype(int)]
        for k in dict.fromkeys(pick):
            w = ds.workspaces[k]
            yield env, int(k), ds.workspace(k), w["start"], w["goal"], dataset_robot(ds)


def _summary(entries, tol):
    out = {}
    for env in sorted({e["env"] for e in entries}):
        mine = [e for e in entries if e["env"] == env and e["long_best"] is not None]
        good = [e for e in mine if e["lattice"] is not None
                and e["lattice"] <= e["long_best"] * (1 + tol)]
        out[env] = {"workspaces": len(mine), "at_least_as_good": len(good),
                    "share": round(len(good) / len(mine), 4) if mine else None,
                    "median_gain_pct": round(statistics.median(
                        100 * (e["long_best"] - e["lattice"]) / e["long_best"]
                        for e in mine if e["lattice"] is not None), 3) if good else None,
                    "lattice_seconds_median": round(statistics.median(
                        e["lattice_seconds"] for e in mine), 2) if mine else None,
                    "lattice_seconds_max": round(max(
                        e["lattice_seconds"] for e in mine), 2) if mine else None}
    allm = [e for e in entries if e["long_best"] is not None and e["env"] != "sample_map"]
    good = [e for e in allm if e["lattice"] is not None
            and e["lattice"] <= e["long_best"] * (1 + tol)]
    out["all_distributions"] = {"workspaces": len(allm), "at_least_as_good": len(good),
                                "share": round(len(good) / len(allm), 4) if allm else None}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/published", help="published datasets directory")
    ap.add_argument("--per-env", type=int, default=10, help="workspaces per distribution")
    ap.add_argument("--time", type=float, default=20.0, help="seconds per long run (work clock)")
    ap.add_argument("--planners", nargs="+", default=["BITstar", "RRTstar"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--tolerance", type=float, default=0.005)
    ap.add_argument("--out", default="reports/optimum_check.json")
    args = ap.parse_args()
    done = {}
    if os.path.exists(args.out):
        with open(args.out, encoding="utf-8") as f:
            done = {(e["env"], e["workspace"]): e for e in json.load(f)["entries"]}
    t_start = time.monotonic()
    for env, k, ws, start, goal, robot in _problems(args.data, args.per_env):
        if (env, k) in done:
            continue
        ctx = PlanningContext(ws, robot)
        lat = lattice_optimum(ctx, start, goal, RunConfig().goal_tolerance, seed=k + 1)
        runs = []
        for planner in args.planners:
            for seed in args.seeds:
                res = ctx.plan(tuple(start), tuple(goal), PlannerSpec(planner),
                               RunConfig(running_time=args.time, steps=10,
                                         phase1_time=args.time, seed=seed, clock="work"))
                runs.append({"planner": planner, "seed": seed,
                             "cost": float(res.cost) if res.status == "solved" else None})
        costs = [r["cost"] for r in runs if r["cost"] is not None]
        entry = {"env": env, "workspace": k,
                 "lattice": lat.lattice_cost if math.isfinite(lat.lattice_cost) else None,
                 "lattice_raw": lat.lattice_raw if math.isfinite(lat.lattice_raw) else None,
                 "lattice_seconds": round(lat.seconds, 3), "expansions": lat.expansions,
                 "relaxed": lat.relaxed if math.isfinite(lat.relaxed) else None,
                 "long_best": min(costs) if costs else None, "long_runs": runs}
        done[(env, k)] = entry
        print(json.dumps(entry), flush=True)
        entries = list(done.values())
        report = {"command": "scripts/check_optimum.py " + " ".join(
                      f"--{k.replace('_', '-')} "
                      + (" ".join(map(str, v)) if isinstance(v, list) else str(v))
                      for k, v in vars(args).items()),
                  "date": time.strftime("%Y-%m-%d"), "machine": f"{os.cpu_count()} cores",
                  "tolerance": args.tolerance, "seconds_per_long_run": args.time,
                  "summary": _summary(entries, args.tolerance), "entries": entries}
        tmp = args.out + ".tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=1)
        os.replace(tmp, args.out)
    print(json.dumps({"seconds": round(time.monotonic() - t_start, 1)}))


if __name__ == "__main__":
    main()
