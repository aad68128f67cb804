"""`metareason train`: fit a stopping policy (or all of them) from profile datasets."""
from __future__ import annotations

import json
import shlex
import sys

DESCRIPTION = """\
Train a stopping policy from one or more datasets written by `metareason generate`.

Split (the same everywhere): workspaces whose (map, start, goal) hash falls in the project-wide
held-out set (datasets.is_held_out, 20%) are never used here; `metareason evaluate` tests on
exactly those. The rest is split again by workspace into fitting and validation parts
(--val-fraction, --seed) for early stopping and hyper-parameter choice.

The policy sees q computed with --normaliser (ground_truth: the reference optimum; geodesic,
straight_line or cnn: that normaliser's prediction); labels and utilities always use the
reference optimum. The model file (.npz + JSON manifest: method, features, w, planner, data spec
and hash, seed, validation metrics, command line) loads without executing code.

--method all --out DIR writes DIR/<planner>/<method>.npz for every method and every planner in
the data (the layout `metareason evaluate --models` and the meta-reasoner node read).
"""


def add_parser(sub) -> None:
    from metareason_ros.core.policies.registry import METHODS

    p = sub.add_parser("train", help="train stopping policies from datasets",
                       description=DESCRIPTION,
                       formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("--method", required=True,
                   choices=sorted(METHODS) + ["all", "cnn"],
                   help="policy to train; 'all': every policy; 'cnn': the learned normaliser")
    p.add_argument("--data", nargs="+", required=True, metavar="DIR", help="dataset directories")
    p.add_argument("--planner", default=None,
                   help="planner whose runs to train on (needed when the data holds several, "
                        "unless --method all)")
    p.add_argument("--w", nargs="+", type=float, default=[0.8, 0.6, 0.4, 0.2],
                   help="trade-offs to tune for (default: %(default)s); policies work for any w")
    p.add_argument("--out", required=True,
                   help="model file (.npz), or a directory for --method all")
    p.add_argument("--seed", type=int, default=0, help="training seed (default: 0)")
    p.add_argument("--val-fraction", type=float, default=0.2,
                   help="share of training workspaces used for validation (default: 0.2)")
    p.add_argument("--normaliser", default="ground_truth",
                   help="what the policy's q is computed with (default: ground_truth); "
                        "evaluate with the same --normaliser")
    p.add_argument("--models", default=None,
                   help="model directory holding normaliser/cnn.pt (for --normaliser cnn)")
    p.add_argument("--features", default=None,
                   help="model_based: feature set, e.g. t,q,q_prev or t,q,slope,flatness "
                        "(default: the best of t,q / t,q,q_prev / t,q,slope on validation)")
    p.add_argument("--methods", nargs="+", default=None,
                   help="with --method all: only these methods")
    p.add_argument("--quick", action="store_true", help="small networks, few epochs (tests)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)



def run(args) -> int:
    if args.method == "cnn":
        from metareason_ros.cli.train_normaliser import train_cnn_command

        return train_cnn_command(args)
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.training.training_jobs import train_policies

    command = "metareason " + " ".join(shlex.quote(a) for a in sys.argv[1:]) \
        if sys.argv and sys.argv[0].endswith("metareason") else " ".join(
            shlex.quote(a) for a in sys.argv)
    summary = train_policies(
        args.data, args.method, args.out, args.planner, args.w, seed=args.seed,
        val_fraction=args.val_fraction, normaliser=args.normaliser, models=args.models,
        features=args.features, methods=args.methods, quick=args.quick,
        progress=not args.no_progress, command=command)
    print(json.dumps({"trained": summary}, indent=None))
    return 0
