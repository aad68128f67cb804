"""How far can a stopping rule that sees only the past get on these profiles?

The oracle knows each run's future; G = 1 means matching it. This script measures what the
learned rules reach when they are given what no real policy has, to tell a weak method from a
target the data do not allow:

- ``@test``: the rule fitted on the held-out profiles themselves (the ones it is scored on). DOS
  keeps its usual 4-fold training, so each member early-stops on a fold of the test set and has
  seen the other three quarters' outcomes: an optimistic figure for its class, not a bound.
- ``@test/gt``: the same, with the true optimum as the normaliser (no normaliser error).
- a learning curve: DOS and the model-based method trained on 25%, 50% and 100% of the training
  workspaces, scored on the same held-out set (does more data move G?).

Everything is scored like `metareason evaluate` (held-out workspaces, the CNN's q, G against the
shipped fixed time). Writes JSON and a Markdown table:

    .venv/bin/python -m metareason_ros.offline.studies.ceiling \\
        --data data/published/{two_passages,forest,maze,bugtrap,rooms} --models models \\
        --out reports/ceiling
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import numpy as np

from metareason_ros.core.policies.registry import load_policy_for
from metareason_ros.offline.evaluation.scoring import evaluate, summarise
from metareason_ros.offline.reports import finite
from metareason_ros.offline.training.policy_training import train_method
from metareason_ros.offline.training.profilesets import load_many

MODULE = "metareason_ros.offline.studies.ceiling"  # run as python -m MODULE

WS = (0.8, 0.6, 0.4, 0.2)
SHIPPED = ("fixed_time", "best_fixed_time", "model_based", "dos")


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def ceiling(data_dirs, models: str, planner: str, fractions, seed: int) -> dict:
    """{w: {column: row}} as offline.evaluation.scoring.evaluate, for one planner."""
    t0 = time.monotonic()
    data = load_many(data_dirs, planner=planner, normaliser="cnn", model_dir=models)
    train, test = data.subset(~data.held_out), data.subset(data.held_out)
    pols = {m: load_policy_for(os.path.join(models, "policies"), m, planner) for m in SHIPPED}
    for m in ("best_fixed_time", "model_based", "dos"):
        pols[f"{m}@test"], _ = train_method(m, test, WS, seed=seed)
    # the same profiles, told the true optimum: fit and score with ground truth q
    gt_test = dataclasses.replace(test, predicted=test.optimum)
    gt_dos, _ = train_method("dos", gt_test, WS, seed=seed)
    ids = np.unique(train.workspace_id)
    np.random.default_rng(seed).shuffle(ids)
    for frac in fractions:
        sub = train.subset(np.isin(train.workspace_id, ids[:max(2, int(frac * len(ids)))]))
        for m in ("model_based", "dos"):
            pols[f"{m}@{frac:g}"], _ = train_method(m, sub, WS, seed=seed)
    res = evaluate(pols, test, WS)
    # the ground-truth rule sees other q: evaluate it on its own set, with the same baselines
    res_gt = evaluate({"fixed_time": pols["fixed_time"],
                       "best_fixed_time": pols["best_fixed_time"], "dos@test/gt": gt_dos},
                      gt_test, WS)
    for w in res:
        res[w]["dos@test/gt"] = res_gt[w]["dos@test/gt"]
    _log(f"ceiling: {planner}: {len(test)} held-out profiles, {len(train)} training, "
         f"{time.monotonic() - t0:.0f} s")
    return {"cells": res, "test_profiles": len(test), "training_profiles": len(train),
            "test_workspaces": int(len(np.unique(test.workspace_id)))}


def markdown(results: dict, columns) -> str:
    lines = ["| planner | w | oracle - fixed time | " + " | ".join(columns) + " |",
             "|---|---|---|" + "---|" * len(columns)]
    cells = {p: r["cells"] for p, r in results.items()}
    for planner, res in cells.items():
        for w, rows in res.items():
            gap = rows["oracle"]["mean"] - rows["fixed_time"]["mean"]
            lines.append(f"| {planner} | {w} | {gap:.3f} | " + " | ".join(
                f"{rows[c]['G_fixed_time']:.2f}" for c in columns) + " |")
    means = [summarise(cells, c)["mean_G_fixed_time"] for c in columns]
    lines.append("| **mean G** | | | " + " | ".join(f"**{m:.3f}**" for m in means) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+", required=True, help="dataset directories")
    p.add_argument("--models", default="models", help="the shipped models (policies/, normaliser/)")
    p.add_argument("--planner", nargs="+", default=["RRTstar", "PRMstar", "LazyPRMstar"])
    p.add_argument("--fractions", nargs="*", type=float, default=[0.25, 0.5],
                   help="shares of the training workspaces for the learning curve")
    p.add_argument("--seed", type=int, default=2021)
    p.add_argument("--out", default="reports/ceiling", help="writes OUT.json and OUT.md")
    args = p.parse_args(argv)
    results = {pl: ceiling(args.data, args.models, pl, args.fractions, args.seed)
               for pl in args.planner}
    columns = (["best_fixed_time", "model_based", "dos"]
               + [f"{m}@{f:g}" for f in args.fractions for m in ("model_based", "dos")]
               + ["best_fixed_time@test", "model_based@test", "dos@test", "dos@test/gt"])
    cells = {pl: r["cells"] for pl, r in results.items()}
    summary = {c: summarise(cells, c) for c in columns}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out + ".json", "w", encoding="utf-8") as f:
        # a cell whose oracle equals its fixed time has no G: null, so the JSON stays standard
        json.dump(finite({"command": " ".join(["python -m", MODULE] + (argv or sys.argv[1:])),
                          "results": results, "summary": summary}), f, indent=1, default=float,
                  allow_nan=False)
    table = markdown(results, columns)
    with open(args.out + ".md", "w", encoding="utf-8") as f:
        f.write("# G (vs the paper's fixed time) of rules given more than a real policy has\n\n"
                + table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
