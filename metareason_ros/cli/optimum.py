"""`metareason optimum` and `metareason rerun`: relabel or re-run an existing dataset in place
(resumable; see offline/generation/relabel.py)."""
from __future__ import annotations

import json


def add_parser(sub) -> None:
    p = sub.add_parser(
        "optimum", help="lattice optima for a dataset's workspaces (resumable)",
        description="Search the lattice optimum (A* on the C-space map, shortened, verified with "
                    "the exact check) of every workspace of each dataset and store it beside "
                    "the runs (optima/); reading the dataset then scores against the least of "
                    "it and the reference runs. Rerun the same command after an interruption "
                    "to finish.")
    p.add_argument("--data", nargs="+", required=True, help="dataset directories")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--limit", type=int, default=None,
                   help="at most this many new workspaces per dataset (grow in steps)")
    p.add_argument("--redo-older", action="store_true",
                   help="also search again the workspaces whose optimum an older method found "
                        "(the manifest's optimum.methods counts them); the new one is read")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_optimum)
    r = sub.add_parser(
        "rerun", help="run one planner again on a dataset's workspaces (resumable)",
        description="Run --planner again on every workspace of each dataset with the same seeds, "
                    "the current profile recorder and work clock, beside the original runs "
                    "(reruns/PLANNER/). Once complete, reading the dataset takes that planner's "
                    "runs from the rerun.")
    r.add_argument("--data", nargs="+", required=True, help="dataset directories")
    r.add_argument("--planner", required=True, help="OMPL planner name, e.g. PRMstar")
    r.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    r.add_argument("--limit", type=int, default=None,
                   help="at most this many new workspaces per dataset (grow in steps)")
    r.add_argument("--work-model", default=None, help="work clock model (default: that of a "
                   "rerun already there, else the current one)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=run_rerun)


def run_optimum(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.generation.dataset_jobs import relabel_datasets

    for path, done in relabel_datasets(args.data, args.workers, not args.no_progress,
                                       args.limit, args.redo_older):
        print(json.dumps({path: done}), flush=True)
    return 0


def run_rerun(args) -> int:
    from metareason_ros.offline.generation.dataset_jobs import rerun_datasets

    for path, done in rerun_datasets(args.data, args.planner, args.workers,
                                     not args.no_progress, args.limit, args.work_model):
        print(json.dumps({path: done}), flush=True)
    return 0
