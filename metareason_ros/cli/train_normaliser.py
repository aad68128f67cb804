"""`metareason train --method cnn`: the CNN normaliser, cross-validated, trained and saved.

Called from cli/train.py, which owns the argument parser (--data, --out, --seed, --quick);
``--cnn-mode`` and ``--folds`` are read when that parser defines them.
"""
from __future__ import annotations

import os
import shlex
import sys

from metareason_ros.offline.training.cnn_training import DEFAULT_GRID, train_from_datasets
from metareason_ros.offline.reports import dump_json


def out_stem(out: str) -> str:
    """``models/`` -> models/normaliser/cnn; ``x.pt`` / ``x.json`` / ``x`` -> x."""
    if out.endswith((".pt", ".json")):
        return out.rsplit(".", 1)[0]
    if out.endswith(os.sep) or os.path.isdir(out):
        return os.path.join(out, "normaliser", "cnn")
    return out


def train_cnn_command(args) -> int:
    data = args.data if isinstance(args.data, (list, tuple)) else [args.data]
    quick = bool(getattr(args, "quick", False))
    mode = getattr(args, "cnn_mode", None) or "hybrid"
    folds = getattr(args, "folds", None) or (1 if quick else 2)
    seed = int(getattr(args, "seed", 0) or 0)
    stem = out_stem(args.out)
    metrics = train_from_datasets(
        data, stem, mode=mode, seed=seed, folds=folds, epochs=30 if quick else 150,
        grid=DEFAULT_GRID[:1] if quick else DEFAULT_GRID,
        progress=not getattr(args, "no_progress", False),
        extra={"command": "metareason " + " ".join(shlex.quote(a) for a in sys.argv[1:])})
    print(dump_json({"out": stem + ".pt", "manifest": stem + ".json", **{
        k: metrics.get(k) for k in ("val_accuracy", "held_out_accuracy",
                                    "held_out_accuracy_per_distribution", "n_train",
                                    "n_held_out", "train_s")}}))
    return 0
