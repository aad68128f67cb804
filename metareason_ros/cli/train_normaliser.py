"""`metareason train --method cnn`: the CNN normaliser, cross-validated, trained and saved.

Called from cli/train.py, which owns the argument parser (--data, --out, --seed, --quick);
``--cnn-mode`` and ``--folds`` are read when that parser defines them.
"""
from __future__ import annotations

import shlex
import sys


def train_cnn_command(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.training.training_jobs import train_cnn_normaliser
    from metareason_ros.offline.reports import dump_json

    data = args.data if isinstance(args.data, (list, tuple)) else [args.data]
    out = train_cnn_normaliser(
        data, args.out, mode=getattr(args, "cnn_mode", None) or "hybrid",
        seed=int(getattr(args, "seed", 0) or 0), folds=getattr(args, "folds", None),
        quick=bool(getattr(args, "quick", False)),
        progress=not getattr(args, "no_progress", False),
        command="metareason " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    print(dump_json(out))
    return 0
