"""`metareason parallel-study`: the stopping methods on the profiles of k planner instances."""
from __future__ import annotations

import argparse
import json
import os
import sys

from metareason_ros.cli.common import add_quality_normaliser_args

TABLE3_DATA = ["data/published/two_passages", "data/published/forest", "data/published/maze",
               "data/published/bugtrap", "data/published/rooms"]

DESCRIPTION = """\
What do k planner instances per request (different seeds, one per core, the best path kept)
give a stopping rule?

The profile of k instances is derived from k recorded runs of one (workspace, planner): the
elementwise minimum of their cost profiles aligned on the time since the request (a run is
+inf before its first solution; the joint profile starts at the earliest first solution and
runs the same running time). Groups: every combination of k runs of a workspace when there are
at most --max-groups, else --max-groups distinct ones drawn with --seed (4 runs: k = 1: 4,
k = 2: 6, k = 4: 1 per workspace).

Per k and planner, on Table III's held-out split (datasets.is_held_out): the oracle, fixed time
and best fixed time fitted on the k-instance training profiles, the shipped dos and
model_based (--models) applied as they are (dos_shipped, model_based_shipped), and dos and
model_based retrained on the k-instance training profiles (the shipped file is reused where its
training data is exactly these profiles, as at k = 1). Reported per (planner, w) cell and as
means over the cells: mean U, G vs fixed time and vs best fixed time, path cost over the
optimum at the stop, planning time, first-solution time.
"""


def add_parser(sub) -> None:
    from metareason_ros.offline.studies.instances import DEFAULT_MAX_GROUPS, RETRAINED

    p = sub.add_parser("parallel-study", help="stopping policies on the best of k runs",
                       description=DESCRIPTION,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+", default=TABLE3_DATA, metavar="DIR",
                   help="dataset directories with several runs per workspace (default: Table "
                        "III's: %(default)s)")
    p.add_argument("--k", nargs="+", type=int, default=[1, 2, 4], metavar="K",
                   help="instance counts (default: %(default)s)")
    p.add_argument("--w", nargs="+", type=float, default=[0.8, 0.6, 0.4, 0.2],
                   help="trade-offs (default: %(default)s)")
    p.add_argument("--planner", nargs="+", default=None, help="only these planners")
    add_quality_normaliser_args(p, "directory with normaliser/cnn.pt (default: --models)")
    p.set_defaults(normaliser="cnn")
    p.add_argument("--models", default="models", metavar="DIR",
                   help="the shipped model set (policies/<planner>/) (default: %(default)s)")
    p.add_argument("--retrain", nargs="*", default=list(RETRAINED), choices=list(RETRAINED),
                   help="methods retrained per k (default: %(default)s; none: only the "
                        "baselines are fitted per k)")
    p.add_argument("--max-groups", type=int, default=DEFAULT_MAX_GROUPS, metavar="N",
                   help="groups of k runs per (workspace, planner) at most (default: "
                        "%(default)s)")
    p.add_argument("--train-groups", type=int, default=None, metavar="N",
                   help="groups per (workspace, planner) in the training sets for k > 1 at "
                        "most (default: --max-groups; fewer make retraining cheaper; k = 1 "
                        "trains on every run)")
    p.add_argument("--train-opt", action="append", default=[],
                   metavar="[K:]METHOD.KEY=VALUE",
                   help="a training option of a retrained method, e.g. dos.members=2, or "
                        "for one instance count only, e.g. 4:dos.min_steps=1000 (repeatable; "
                        "default: the shipped models' settings)")
    p.add_argument("--retrain-k1", action="store_true",
                   help="retrain at k = 1 too (default: the shipped models, trained on single "
                        "runs, stand for it)")
    p.add_argument("--seed", type=int, default=2021,
                   help="training and group-drawing seed (default: %(default)s, the shipped "
                        "models')")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="run the (k, planner) stages on N processes (default: %(default)s)")
    p.add_argument("--checkpoint", default=None, metavar="DIR",
                   help="keep each finished stage, the retrained model files and the "
                        "normaliser's predictions here; a rerun does only what is missing")
    p.add_argument("--ship-models", default=None, metavar="DIR",
                   help="copy the per-k model sets into DIR/<k>/policies/<planner>/ (e.g. "
                        "models/instances), through the shipping gate: fixed_time and "
                        "best_fixed_time, and each retrained "
                        "method whose mean U over the planner's held-out cells beats the "
                        "shipped one's; k = 1 is skipped (the shipped set is its own)")
    p.add_argument("--json", default=None, metavar="OUT.json", help="write all numbers here")
    p.add_argument("--out", default=None, metavar="REPORT.md", help="write the report here")
    p.add_argument("--from-json", default=None, metavar="STUDY.json",
                   help="compute nothing: write --out again from an earlier --json")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def run(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.studies.instances import (parallel_study, read_study,
                                                          ship_model_sets, write_study)
    from metareason_ros.offline.reports import dump_json, finite

    for opt, path in (("--json", args.json), ("--out", args.out)):
        parent = os.path.dirname(os.path.abspath(path)) if path else None
        if parent and not os.path.isdir(parent):
            raise ValueError(f"{opt}: the folder of {path} does not exist")
    if args.from_json is not None:
        study = read_study(args.from_json)
    else:
        for d in args.data:
            if not os.path.isdir(d):
                raise ValueError(f"--data: {d} is not a directory")
        if not os.path.isdir(os.path.join(args.models, "policies")):
            raise ValueError(f"--models: {args.models} has no policies/ folder (give the "
                             "shipped model set, e.g. models)")
        if args.ship_models and not args.json:
            raise ValueError("--ship-models: give --json too (the shipped manifests name the "
                             "evaluation their gate record comes from)")
        if args.workers < 1:
            raise ValueError(f"--workers: {args.workers} is not a number of processes; give "
                             "1 or more")
        study = parallel_study(args.data, ks=args.k, ws=args.w, planners=args.planner,
                               normaliser=args.normaliser,
                               normaliser_models=args.normaliser_models, models=args.models,
                               seed=args.seed, max_groups=args.max_groups,
                               train_groups=args.train_groups, retrain=args.retrain,
                               method_opts=_train_opts(args.train_opt, args.retrain),
                               retrain_k1=args.retrain_k1, checkpoint=args.checkpoint,
                               progress=not args.no_progress, argv=list(sys.argv),
                               workers=args.workers)
        if args.ship_models:
            study["shipped_model_sets"] = ship_model_sets(study, args.ship_models, args.json)
        study = json.loads(dump_json(finite(study)))
    print(write_study(study, json_path=args.json, out=args.out))
    return 0


def _train_opts(items, methods) -> dict:
    """{method: {key: number}} from --train-opt METHOD.KEY=VALUE items, and {k: {method: {key:
    number}}} from K:METHOD.KEY=VALUE ones."""
    out = {}
    for item in items:
        head, sep, value = item.partition("=")
        k, colon, head = head.rpartition(":")
        method, dot, key = head.partition(".")
        if not sep or not dot or not key:
            raise ValueError(f"--train-opt: expected [K:]METHOD.KEY=VALUE (e.g. dos.members=2 "
                             f"or 4:dos.min_steps=1000), got {item!r}")
        if colon and not (k.isdigit() and int(k) >= 1):
            raise ValueError(f"--train-opt: {item!r}: {k!r} before ':' must be an instance "
                             "count (1 or more)")
        if method not in methods:
            raise ValueError(f"--train-opt: {method!r} is not a retrained method (--retrain "
                             f"{' '.join(methods) or 'is empty'})")
        try:
            num = float(value)
        except ValueError:
            raise ValueError(f"--train-opt: {item!r}: the value must be a number") from None
        dest = out.setdefault(int(k), {}) if colon else out
        dest.setdefault(method, {})[key] = int(num) if num.is_integer() else num
    return out


__all__ = ["add_parser", "run"]
