"""The reference optimum against long sampling runs, per distribution (resumable JSON report).

    .venv/bin/python -m metareason_ros.offline.optimum.check --per-env 50 --time 20 --clock cpu \
        --planners BITstar RRTstar --seeds 1 --jobs 2 --out reports/optimum_check.json

For workspaces drawn evenly from each published dataset (and the bundled sample map with its
demo start and goal), runs each planner for --time seconds (seeded; the "cpu" clock counts the
worker process's CPU time, so other load does not shorten a run) and compares the best of those
long runs with (a) the lattice optimum (offline/optimum/lattice.py) computed here and (b) the
optimum the dataset stores and scores with (``best_known_optimum``: the lattice of the method
that searched it, the reference runs and every run's final cost) and (c) the optimum the
current method stores (``method_optimum``: the lattice found here, combined with the same
sampling costs). "at least as good" means optimum <= long-run best x 1.005.
Finished entries are kept in --out, so a rerun resumes; the summary is rewritten after every
workspace, with a markdown table beside it (same name, .md). ``--relattice`` recomputes only
the lattice columns with the current code (the long runs and their settings stay);
``--summarise`` rewrites the summary with the optima the datasets store now.
"""
import argparse
import functools
import json
import math
import os
import statistics
import time

import numpy as np
import yaml

from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext, RunConfig
from metareason_ros.core.process_pool import pool_map
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.data import SAMPLE_MAP
from metareason_ros.offline.generation.datasets import dataset_robot, load_dataset
from metareason_ros.offline.optimum.lattice import METHOD, lattice_optimum

MODULE = "metareason_ros.offline.optimum.check"  # run as python -m MODULE

ENVS = ("two_passages", "forest", "maze", "bugtrap", "rooms")


def _problem_ids(data_dir, per_env):
    yield "sample_map", 0
    for env in ENVS:
        ids = sorted(load_dataset(os.path.join(data_dir, env)).workspaces)
        pick = [ids[i] for i in np.linspace(0, len(ids) - 1, per_env).round().astype(int)]
        for k in dict.fromkeys(pick):
            yield env, int(k)


def _problem(data_dir, env, k):
    """(workspace, start, goal, robot, stored optimum) of one problem."""
    if env == "sample_map":
        with open(SAMPLE_MAP, encoding="utf-8") as f:
            meta = yaml.safe_load(f)
        return Workspace.from_yaml(SAMPLE_MAP), meta["start"], meta["goal"], None, None
    ds = load_dataset(os.path.join(data_dir, env))
    w = ds.workspaces[k]
    return ds.workspace(k), w["start"], w["goal"], dataset_robot(ds), \
        float(w["best_known_optimum"])


_SAMPLING: dict = {}


def _sampling_best(data_dir, env, k):
    """The best sampling cost the dataset holds for workspace ``k``: its reference runs and
    every run's final cost (what a relabel combines with the lattice); None for the sample map."""
    if env == "sample_map":
        return None
    if env not in _SAMPLING:
        ds = load_dataset(os.path.join(data_dir, env))
        best = {}
        final = np.asarray(ds.costs, dtype=float)[:, -1]
        for wid, c, ok in zip(ds.workspace_id.tolist(), final, np.asarray(ds.ok, bool)):
            if ok and math.isfinite(c):
                best[int(wid)] = min(best.get(int(wid), math.inf), float(c))
        for wid, w in ds.workspaces.items():
            ref = w.get("sampling_optimum")
            if ref is not None and math.isfinite(ref):
                best[int(wid)] = min(best.get(int(wid), math.inf), float(ref))
        _SAMPLING[env] = best
    v = _SAMPLING[env].get(int(k), math.inf)
    return v if math.isfinite(v) else None


def _stored(data_dir, env, k):
    """The optimum dataset ``env`` stores and scores with for workspace ``k``."""
    if ("stored", env) not in _SAMPLING:
        ds = load_dataset(os.path.join(data_dir, env))
        _SAMPLING["stored", env] = {int(wid): float(w["best_known_optimum"])
                                    for wid, w in ds.workspaces.items()}
    return _SAMPLING["stored", env][int(k)]


def _method(entry):
    """The optimum the current method stores: the lattice combined with the sampling costs."""
    costs = [c for c in (entry.get("lattice"), entry.get("sampling_best")) if c is not None]
    return min(costs) if costs else None


def _lattice(ctx, start, goal, k) -> dict:
    lat = lattice_optimum(ctx, start, goal, RunConfig().goal_tolerance, seed=k + 1)
    fin = (lambda v: v if math.isfinite(v) else None)
    return {"lattice": fin(lat.lattice_cost), "lattice_raw": fin(lat.lattice_raw),
            "lattice_seconds": round(lat.seconds, 3), "expansions": lat.expansions,
            "relaxed": fin(lat.relaxed), "lattice_method": METHOD}


def relattice_one(data_dir, item) -> dict:
    """The lattice columns of one entry, with this code (runs in a pool worker)."""
    env, k = item
    ws, start, goal, robot, _ = _problem(data_dir, env, k)
    return {"env": env, "workspace": k, "sampling_best": _sampling_best(data_dir, env, k),
            **_lattice(PlanningContext(ws, robot), start, goal, k)}


def check_one(args, item) -> dict:
    """One workspace: the lattice optimum and the long runs (runs in a pool worker)."""
    env, k = item
    ws, start, goal, robot, stored = _problem(args["data"], env, k)
    ctx = PlanningContext(ws, robot)
    entry = {"env": env, "workspace": k, "stored_optimum": stored,
             "sampling_best": _sampling_best(args["data"], env, k),
             **_lattice(ctx, start, goal, k)}
    runs = []
    for planner in args["planners"]:
        for seed in args["seeds"]:
            t = time.process_time()
            res = ctx.plan(tuple(start), tuple(goal), PlannerSpec(planner),
                           RunConfig(running_time=args["time"], steps=10,
                                     phase1_time=args["time"], seed=seed,
                                     clock=args["clock"]))
            runs.append({"planner": planner, "seed": seed,
                         "cost": float(res.cost) if res.status == "solved" else None,
                         "cpu_s": round(time.process_time() - t, 2)})
    costs = [r["cost"] for r in runs if r["cost"] is not None]
    entry["long_best"] = min(costs) if costs else None
    entry["long_runs"] = runs
    return entry


def _share(entries, key, tol):
    mine = [e for e in entries if e["long_best"] is not None and e.get(key) is not None]
    good = [e for e in mine if e[key] <= e["long_best"] * (1 + tol)]
    return mine, good


def _summary(entries, tol):
    out = {}
    for env in sorted({e["env"] for e in entries}) + ["all_distributions"]:
        mine = [e for e in entries if (e["env"] == env if env != "all_distributions"
                                       else e["env"] != "sample_map")]
        row = {"workspaces": len([e for e in mine if e["long_best"] is not None])}
        for e in mine:
            e["method_optimum"] = _method(e)
        for key in ("method_optimum", "stored_optimum", "lattice"):
            have, good = _share(mine, key, tol)
            if not have:
                continue
            gains = [100 * (e["long_best"] - e[key]) / e["long_best"] for e in have]
            row[key] = {"compared": len(have), "at_least_as_good": len(good),
                        "share": round(len(good) / len(have), 4),
                        "median_gain_pct": round(statistics.median(gains), 3),
                        "worst_gain_pct": round(min(gains), 3)}
        secs = [e["lattice_seconds"] for e in mine]
        if secs:
            row["lattice_seconds_median"] = round(statistics.median(secs), 2)
            row["lattice_seconds_max"] = round(max(secs), 2)
        out[env] = row
    return out


def markdown(report: dict) -> str:
    """The summary as a table: per distribution, how often each optimum is at least as good
    as the best long run, and the lattice's time."""
    lines = [f"Optimum against the best of {', '.join(report['planners'])} runs of "
             f"{report['seconds_per_long_run']:g} s ({report['clock']} clock, seeds "
             f"{', '.join(map(str, report['seeds']))}); at least as good: within "
             f"{100 * report['tolerance']:g}%. Gain: (long run - optimum) / long run.", "",
             "| distribution | workspaces | optimum (lattice + sampling) at least as good | "
             "its median / worst gain | stored optimum at least as good | its median / worst "
             "gain | lattice alone | lattice s (median / max) |", "|---|---|---|---|---|---|---|---|"]
    for env, row in report["summary"].items():
        cells = []
        for key in ("method_optimum", "stored_optimum", "lattice"):
            r = row.get(key)
            text = [f"{r['at_least_as_good']} of {r['compared']} ({100 * r['share']:.1f}%)",
                    f"{r['median_gain_pct']:+.2f}% / {r['worst_gain_pct']:+.2f}%"] if r \
                else ["-", "-"]
            cells += text if key != "lattice" else text[:1]
        secs = (f"{row['lattice_seconds_median']:.1f} / {row['lattice_seconds_max']:.1f}"
                if "lattice_seconds_median" in row else "-")
        lines.append(f"| {env} | {row['workspaces']} | " + " | ".join(cells) + f" | {secs} |")
    return "\n".join(lines) + "\n"


def _write(path, args, entries, started, previous=None, mode="relattice"):
    """The report; with ``previous`` (a --relattice or --summarise call) the long runs'
    settings stay its."""
    command = f"python -m {MODULE} " + " ".join(
        f"--{k.replace('_', '-')} " + (" ".join(map(str, v)) if isinstance(v, list) else str(v))
        for k, v in vars(args).items() if k not in ("relattice", "summarise"))
    report = {"command": command, "date": time.strftime("%Y-%m-%d"),
              "machine": f"{os.cpu_count()} cores", "tolerance": args.tolerance,
              "seconds_per_long_run": args.time, "clock": args.clock,
              "planners": args.planners, "seeds": args.seeds}
    if previous is not None:
        report.update({k: previous[k] for k in report if k in previous})
        report["relattice"] = previous.get("relattice")
        report[mode] = {"command": f"{command} --{mode}", "date": time.strftime("%Y-%m-%d")}
        report["wall_seconds_long_runs"] = previous.get(
            "wall_seconds_long_runs", previous.get("wall_seconds_this_call"))
    report.update({"lattice_method": METHOD, "summary": _summary(entries, report["tolerance"]),
                   "entries": sorted(entries, key=lambda e: (e["env"], e["workspace"]))})
    report["wall_seconds_this_call"] = round(time.monotonic() - started, 1)
    for name, text in ((path, json.dumps(report, indent=1)),
                       (os.path.splitext(path)[0] + ".md", markdown(report))):
        tmp = name + ".tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, name)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/published", help="published datasets directory")
    ap.add_argument("--per-env", type=int, default=10, help="workspaces per distribution")
    ap.add_argument("--time", type=float, default=20.0, help="seconds per long run")
    ap.add_argument("--clock", choices=("cpu", "work", "wall"), default="cpu")
    ap.add_argument("--planners", nargs="+", default=["BITstar", "RRTstar"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--tolerance", type=float, default=0.005)
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--relattice", action="store_true",
                    help="recompute the lattice columns of --out with this code; no long runs")
    ap.add_argument("--summarise", action="store_true",
                    help="only rewrite --out's summary with the optima the datasets store "
                         "now (and their sampling costs); no search")
    ap.add_argument("--out", default="reports/optimum_check.json")
    args = ap.parse_args(argv)
    started = time.monotonic()
    done, previous = {}, None
    if os.path.exists(args.out):
        with open(args.out, encoding="utf-8") as f:
            previous = json.load(f)
        done = {(e["env"], e["workspace"]): e for e in previous["entries"]}
    if args.summarise:  # with the optima the datasets store now (after a relabel, say)
        for (env, k), e in done.items():
            e.setdefault("sampling_best", _sampling_best(args.data, env, k))
            if env != "sample_map":
                e["stored_optimum"] = _stored(args.data, env, k)
        _write(args.out, args, list(done.values()), started, previous, "summarise")
        return
    if args.relattice:
        def update(part):
            done[(part["env"], part["workspace"])].update(part)
            print(part["env"], part["workspace"], part["lattice"], flush=True)

        pool_map(functools.partial(relattice_one, args.data), sorted(done), args.jobs, update)
        _write(args.out, args, list(done.values()), started, previous)
        return
    todo = [p for p in _problem_ids(args.data, args.per_env) if p not in done]

    def accept(entry):
        done[(entry["env"], entry["workspace"])] = entry
        print(json.dumps({k: entry[k] for k in ("env", "workspace", "lattice", "stored_optimum",
                                                 "long_best")}), flush=True)
        _write(args.out, args, list(done.values()), started)

    pool_map(functools.partial(check_one, vars(args)), todo, args.jobs, accept)
    print(json.dumps({"seconds": round(time.monotonic() - started, 1)}))


if __name__ == "__main__":
    main()
