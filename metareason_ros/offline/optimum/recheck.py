"""Plan one dataset workspace again with longer reference runs, to judge its stored optimum.

    .venv/bin/python -m metareason_ros.offline.optimum.recheck data/published/two_passages 42 \
        --planner BITstar --time 8 --seeds 1 2

Prints the stored reference runs and best-known optimum, then the cost of each new run (work
clock, seeded: repeatable). A new cost well below the stored optimum means the references missed
the best route (the label is an upper bound, not the optimum); the dataset is not changed.
"""
import argparse
import json

from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext, RunConfig
from metareason_ros.offline.generation.datasets import dataset_robot, load_dataset


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", help="dataset directory")
    ap.add_argument("workspace", type=int, help="workspace id")
    ap.add_argument("--planner", default="BITstar", help="OMPL planner (default: BITstar)")
    ap.add_argument("--time", type=float, default=8.0, help="seconds per run (work clock)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="OMPL seeds")
    args = ap.parse_args(argv)
    ds = load_dataset(args.dataset)
    if args.workspace not in ds.workspaces:
        raise SystemExit(f"workspace: {args.workspace} is not in {args.dataset} "
                         f"(ids 0..{max(ds.workspaces)})")
    row = ds.workspaces[args.workspace]
    ctx = PlanningContext(ds.workspace(args.workspace), dataset_robot(ds))
    out = {"stored_reference_runs": json.loads(row["reference_runs"]),
           "stored_best_known_optimum": row["best_known_optimum"], "runs": []}
    for seed in args.seeds:
        res = ctx.plan(tuple(row["start"]), tuple(row["goal"]), PlannerSpec(args.planner),
                       RunConfig(running_time=args.time, steps=10, phase1_time=args.time,
                                 seed=seed, clock="work"))
        out["runs"].append({"planner": args.planner, "seed": seed, "seconds": args.time,
                            "status": res.status, "cost": round(float(res.cost), 2)})
        print(json.dumps(out["runs"][-1]), flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
