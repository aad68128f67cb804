"""What `metareason train` runs: stopping policies for one method or every (planner, method),
or the CNN normaliser, each trained on the profiles outside the held-out workspaces and saved.
"""
from __future__ import annotations

import os
import sys
import time

from metareason_ros.core.policies.registry import METHODS
from metareason_ros.offline.training.cnn_training import DEFAULT_GRID, train_from_datasets
from metareason_ros.offline.training.policy_training import train_and_save
from metareason_ros.offline.training.profilesets import load_many, planners_in

# small networks and few epochs (tests)
QUICK = {"mlp": dict(epochs=3, rows_per_epoch=30_000), "rnn": dict(epochs=3, hidden=64),
         "dos": dict(epochs=15, min_steps=60), "model_based": {}}


def _opts(method, quick: bool, features):
    o = dict(QUICK.get(method, {})) if quick else {}
    if method == "model_based" and features:
        o["features"] = features
    return o


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def train_policies(data_dirs, method: str, out: str, planner: str | None, ws, seed: int = 0,
                   val_fraction: float = 0.2, normaliser: str = "ground_truth",
                   models: str | None = None, features: str | None = None, methods=None,
                   quick: bool = False, progress: bool = True, command: str = "") -> list:
    """Train ``method`` on ``planner``'s runs into the model file ``out``, or with ``method``
    'all' every method of ``methods`` (None: all) for ``planner`` (None: every planner in the
    data) into ``out``/<planner>/<method>.npz. Progress on stderr; one summary dict a model."""
    for w in ws:
        if not 0.0 < w < 1.0:
            raise ValueError(f"--w: {w} is not in (0, 1)")
    for d in data_dirs:
        if not os.path.isdir(d):
            raise ValueError(f"--data: {d} is not a directory")
    if method == "all":
        planners = [planner] if planner else planners_in(data_dirs)
        methods = methods or list(METHODS)
        bad = [m for m in methods if m not in METHODS]
        if bad:
            raise ValueError(f"--methods: unknown {bad}")
        jobs = [(pl, m, os.path.join(out, pl, f"{m}.npz")) for pl in planners
                for m in methods]
    else:
        jobs = [(planner, method, out if out.endswith(".npz") else out + ".npz")]
    summary = []
    cache = {}
    for pl, m, target in jobs:
        if pl not in cache:
            cache.clear()
            data = load_many(data_dirs, planner=pl, normaliser=normaliser, model_dir=models)
            train = data.subset(~data.held_out)
            if len(train) == 0:
                raise ValueError(f"--data: no complete {pl or ''} runs outside the "
                                 "held-out workspaces")
            cache[pl] = train
            _log(f"{train.planner}: {len(train)} training profiles from "
                 f"{len(set(train.workspace_id.tolist()))} workspaces "
                 f"({int(data.held_out.sum())} held-out profiles left for evaluation)")
        train = cache[pl]
        t0 = time.monotonic()
        path, policy, info = train_and_save(
            m, train, target, ws=ws, seed=seed, val_fraction=val_fraction,
            progress=progress, command=command, **_opts(m, quick, features))
        val = info["validation"].get("utility", {})
        _log(f"  {train.planner}/{m}: {time.monotonic() - t0:.1f} s -> {path}; validation "
             "utility " + ", ".join(f"w={w}: {u:.4f}" for w, u in val.items()))
        summary.append({"planner": train.planner, "method": m, "path": path,
                        "seconds": info["seconds"], "validation_utility": val})
    return summary


def out_stem(out: str) -> str:
    """``models/`` -> models/normaliser/cnn; ``x.pt`` / ``x.json`` / ``x`` -> x."""
    if out.endswith((".pt", ".json")):
        return out.rsplit(".", 1)[0]
    if out.endswith(os.sep) or os.path.isdir(out):
        return os.path.join(out, "normaliser", "cnn")
    return out


def train_cnn_normaliser(data_dirs, out: str, mode: str = "hybrid", seed: int = 0,
                         folds: int | None = None, quick: bool = False, progress: bool = True,
                         command: str = "") -> dict:
    """The CNN normaliser, cross-validated over ``folds`` (None: 1 with ``quick``, else 2),
    trained and saved at :func:`out_stem` (``out``); its files and metrics as a dict."""
    folds = folds or (1 if quick else 2)
    stem = out_stem(out)
    metrics = train_from_datasets(
        data_dirs, stem, mode=mode, seed=seed, folds=folds, epochs=30 if quick else 150,
        grid=DEFAULT_GRID[:1] if quick else DEFAULT_GRID, progress=progress,
        extra={"command": command})
    return {"out": stem + ".pt", "manifest": stem + ".json", **{
        k: metrics.get(k) for k in ("val_accuracy", "held_out_accuracy",
                                    "held_out_accuracy_per_distribution", "n_train",
                                    "n_held_out", "train_s")}}
