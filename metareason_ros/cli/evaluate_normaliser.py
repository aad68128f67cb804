"""`metareason evaluate-normaliser`: the paper's Tables I and II for every normaliser.

Table I: accuracy = 100 (1 - mean |predicted - optimal| / optimal) per distribution on the
held-out problems (``datasets.is_held_out``, the split training used). Table II: mean predicted
length, and the mean utility (95% CI) the model-based policy reaches on held-out RRT* profiles
when it is told each normaliser's prediction (scored, as always, with the reference optimum).
"""
from __future__ import annotations

from metareason_ros.core import defaults

DEFAULT_NORMALISERS = defaults.TABLE_NORMALISERS


def add_parser(sub) -> None:
    p = sub.add_parser(
        "evaluate-normaliser", help="normaliser accuracy and its effect on utility (Tables I, II)",
        description=__doc__.split("\n\n", 1)[1])
    p.add_argument("--data", nargs="+", required=True, help="dataset directories")
    p.add_argument("--models", default="models",
                   help="model directory: normaliser/cnn.pt and policies/RRTstar/model_based.npz "
                        "(default: %(default)s)")
    p.add_argument("--normalisers", nargs="+", default=list(DEFAULT_NORMALISERS),
                   help="normalisers to compare (default: %(default)s); extra CNN files as "
                        "cnn:PATH_STEM")
    p.add_argument("--w", nargs="+", type=float, default=[0.8, 0.6, 0.4, 0.2],
                   help="trade-offs of Table II (default: %(default)s)")
    p.add_argument("--planner", default=defaults.PLANNER,
                   help="planner of Table II (default: %(default)s)")
    p.add_argument("--policy", default="model_based",
                   help="policy of Table II (default: %(default)s)")
    p.add_argument("--all", action="store_true",
                   help="score every problem, not only the held-out ones (for data no model saw)")
    p.add_argument("--json", default=None, metavar="FILE", help="write the results as JSON")
    p.add_argument("--out", default=None, metavar="FILE.md", help="write Markdown tables")
    p.add_argument("--plot", default=None, metavar="FILE.png",
                   help="predicted vs optimal length per normaliser")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.evaluation.normaliser_tables import (evaluate_normalisers,
                                                                     markdown, plot_predictions)
    from metareason_ros.offline.reports import dump_json, finite

    res = evaluate_normalisers(args.data, args.models, args.normalisers, args.w, args.planner,
                               args.policy, args.all)
    problems = res.pop("_problems")
    md = markdown(res["table_1"], res["table_2"], args.w, args.all)
    print(md)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(md)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            f.write(dump_json(finite(res)) + "\n")
    if args.plot:
        plot_predictions(res["table_1"], problems, args.plot)
    return 0
