"""`metareason evaluate`: the paper's Tables III and II on held-out workspaces, and a picture."""
from __future__ import annotations

import argparse

from metareason_ros.cli.common import add_quality_normaliser_args

DESCRIPTION = """\
Evaluate trained stopping policies with the paper's protocol.

Test set: the held-out workspaces (datasets.is_held_out, a hash of map, start and goal: the same
set `metareason train` leaves out, so no workspace is in both). The policies see q computed with
--normaliser; every utility is scored with the run's scoring optimum (the best cost known on
its workspace without that run: references and the other runs' final costs, leave-one-out).

Table III: per planner and w, mean utility and 95% CI of every method found in
--models/<planner>/<method>.npz (or --models/policies/...), with the oracle and random stopping,
and G = (U - U_base) / (U_oracle - U_base) against the paper's fixed time and against the best
fixed time. The summary gives each method's mean G over all (planner, w) cells and the cells where
it falls below fixed time beyond the noise (the paired difference's 95% CI, clustered by
workspace, lies below 0).
Table II: held-out NLL and estimation time of the transition model per feature set.
"""


def add_parser(sub) -> None:
    p = sub.add_parser("evaluate", help="Tables III and II on held-out workspaces",
                       description=DESCRIPTION,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+", required=True, metavar="DIR")
    p.add_argument("--models", required=True, help="model directory (see above)")
    p.add_argument("--w", nargs="+", type=float, default=[0.8, 0.6, 0.4, 0.2])
    p.add_argument("--planner", nargs="+", default=None, help="only these planners")
    add_quality_normaliser_args(p, "directory with normaliser/cnn.pt (default: --models)")
    p.add_argument("--ours", default="dos", help="the method the summary leads with")
    p.add_argument("--no-table2", action="store_true", help="skip Table II")
    p.add_argument("--json", default=None, metavar="OUT.json", help="write all numbers here")
    p.add_argument("--out", default=None, metavar="REPORT.md", help="write the report here")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="utility per method and w")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.evaluation.heldout import evaluate_models, write_evaluation

    ev = evaluate_models(args.data, args.models, args.w, planners=args.planner,
                         normaliser=args.normaliser, normaliser_models=args.normaliser_models,
                         table2=not args.no_table2)
    report = write_evaluation(ev, json_path=args.json, md_path=args.out, plot_path=args.plot,
                              ours=args.ours, data=args.data, models=args.models)
    print(report, end="")
    return 0
