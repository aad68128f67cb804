"""`metareason budget-study`: the stopping policies at several running-time budgets."""
from __future__ import annotations

import argparse
import json
import os
import sys

from metareason_ros.cli.common import add_quality_normaliser_args

DESCRIPTION = """\
Does a learned stop gain more, and save more real planning time, at longer budgets?

From datasets recorded with improvement events (the default of `metareason generate`), each
--budgets value b (at most the recorded running time) gives the profiles of the same runs with
budget b and the dataset's T (ProfileDataset.at_budget). Per budget and planner, every method is
trained on the non-held-out workspaces exactly as `metareason train` does and scored on the
held-out ones exactly as `metareason evaluate` does (same split, scoring optimum and normaliser),
with the oracle, random stopping and the full-budget baseline (stop at T).

Reported per budget: mean G vs fixed time and vs best fixed time over the (planner, w) cells,
the cells below fixed time beyond the noise, and the share of the budget each method leaves
unused. t = step / T is normalised by the budget, so one w prices a second less at a longer
budget.
"""


def add_parser(sub) -> None:
    from metareason_ros.core.policies.registry import METHODS

    p = sub.add_parser("budget-study", help="stopping policies at several running-time budgets",
                       description=DESCRIPTION,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+", default=None, metavar="DIR",
                   help="dataset directories recorded with improvement events")
    p.add_argument("--budgets", nargs="+", type=float, default=[1.0, 2.0, 5.0], metavar="S",
                   help="running-time budgets in seconds, each at most the recorded one "
                        "(default: %(default)s)")
    p.add_argument("--w", nargs="+", type=float, default=[0.8, 0.6, 0.4, 0.2],
                   help="trade-offs (default: %(default)s)")
    p.add_argument("--planner", nargs="+", default=None, help="only these planners")
    add_quality_normaliser_args(p, "model directory holding normaliser/cnn.pt (for --normaliser cnn)")
    p.add_argument("--methods", nargs="+", default=None, choices=sorted(METHODS),
                   metavar="METHOD", help="only these methods, plus fixed_time and best_fixed_time "
                                          "(the baselines of G) (default: all: "
                                          + ", ".join(METHODS) + ")")
    p.add_argument("--seed", type=int, default=0, help="training seed (default: 0)")
    p.add_argument("--instances", type=int, default=1, metavar="K",
                   help="study k planner instances per request: each budget's profiles are the "
                        "best of k runs of a workspace (`metareason parallel-study`'s alignment) "
                        "(default: 1)")
    p.add_argument("--max-groups", type=int, default=6, metavar="N",
                   help="with --instances: groups of k runs per (workspace, planner) at most, "
                        "drawn with --seed (default: 6, every pair of 4 runs)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="run the (budget, planner) stages on N processes, one torch thread "
                        "each (default: the CPU count, at most the number of stages; 1 runs "
                        "them in this process)")
    p.add_argument("--json", default=None, metavar="OUT.json", help="write all numbers here")
    p.add_argument("--from-json", default=None, metavar="STUDY.json",
                   help="train and score nothing: write --out and --plot again from the JSON "
                        "of an earlier run (then --data and --json are not needed)")
    p.add_argument("--plot", default=None, metavar="OUT.png",
                   help="mean G and planning time used against the budget")
    p.add_argument("--out", default=None, metavar="REPORT.md", help="write the report here")
    p.add_argument("--no-progress", action="store_true", help="no progress lines or bar")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.studies.budget import budget_study, read_study, write_study
    from metareason_ros.offline.reports import dump_json, finite

    if args.from_json is None:
        if not args.data or not args.json:
            raise ValueError("--data and --json are required (or --from-json STUDY.json to "
                             "redraw the report and plot of an earlier run)")
        for d in args.data:
            if not os.path.isdir(d):
                raise ValueError(f"--data: {d} is not a directory")
    for opt, path in (("--json", args.json), ("--plot", args.plot), ("--out", args.out)):
        parent = os.path.dirname(os.path.abspath(path)) if path else None
        if parent and not os.path.isdir(parent):
            raise ValueError(f"{opt}: the folder of {path} does not exist")
    if args.from_json is not None:
        study = read_study(args.from_json)
    else:
        study = budget_study(args.data, budgets=args.budgets, ws=args.w, planners=args.planner,
                             normaliser=args.normaliser, seed=args.seed, methods=args.methods,
                             progress=not args.no_progress,
                             normaliser_models=args.normaliser_models,
                             argv=list(sys.argv), workers=_workers(args.workers),
                             instances=args.instances, max_groups=args.max_groups)
        study = json.loads(dump_json(finite(study)))
    print(write_study(study, json_path=args.json, out=args.out, plot_path=args.plot))
    return 0


def _workers(n) -> int:
    if n is None:
        return max(1, os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"--workers: {n} is not a number of processes; give 1 or more")
    return n


__all__ = ["add_parser", "run"]
