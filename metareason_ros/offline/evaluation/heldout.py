"""Trained stopping-policy files on the held-out workspaces: the paper's Tables III and II
(`metareason evaluate`; `metareason reproduce` evaluates the candidates and the shipped set).

The test set is datasets.is_held_out's (the workspaces `metareason train` leaves out); the
policies see q computed with the chosen normaliser; every utility is scored with the run's
scoring optimum. The report is offline/reports.py's :func:`table3_markdown`.
"""
from __future__ import annotations

import json
import os
import sys
import time

from metareason_ros.core.modelfiles import manifest_path
from metareason_ros.core.policies.registry import METHODS, load_policy_for
from metareason_ros.core.policies.simple import RandomStopPolicy
from metareason_ros.offline.evaluation.scoring import (evaluate, feature_set_table,
                                                       plot_utilities, summarise)
from metareason_ros.offline.reports import dump_json, finite, nulls_to_nan, table3_markdown
from metareason_ros.offline.training.profilesets import load_many

DEFAULT_WS = (0.8, 0.6, 0.4, 0.2)


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr)


def policy_dir(models: str) -> str:
    """``models/policies`` when there is one, else ``models`` (its <planner>/ folders)."""
    sub = os.path.join(models, "policies")
    return sub if os.path.isdir(sub) else models


def evaluate_models(data, models: str, ws=DEFAULT_WS, planners=None,
                    normaliser: str = "ground_truth", normaliser_models: str | None = None,
                    table2: bool = True, log=_stderr) -> dict:
    """Every method with a file in ``models`` (<planner>/<method>.npz, or policies/...), the
    oracle and random stopping, per planner and w on the held-out profiles of ``data``: the
    evaluation `metareason evaluate --json` writes (Table III under ``table3``, each method's
    mean G under ``summary``, Table II under ``table2`` unless not ``table2``)."""
    t_start = time.monotonic()
    ws = list(ws)
    for w in ws:  # U = w q - (1 - w) t: a trained policy serves 0 < w < 1 only
        if not 0.0 < w < 1.0:
            raise ValueError(f"--w: each trade-off must lie strictly between 0 and 1, got {w:g}")
    pdir = policy_dir(models)
    if not os.path.isdir(pdir):
        raise ValueError(f"--models: {models} is not a directory")
    planners = planners or sorted(d for d in os.listdir(pdir)
                                  if os.path.isdir(os.path.join(pdir, d)))
    if not planners:
        raise ValueError(f"--models: no <planner>/ folders of model files in {pdir}")
    results, tables2, loaded, data_info = {}, {}, {}, {}
    for planner in planners:
        pols = {}
        for m in METHODS:
            try:
                pols[m] = load_policy_for(pdir, m, planner)
            except FileNotFoundError:
                continue
        if not pols:
            log(f"evaluate: no model files for {planner} in {pdir}; skipped")
            continue
        if "fixed_time" not in pols:
            log(f"evaluate: {planner}: no fixed_time model, G vs fixed time is n/a")
        profiles = load_many(data, planner=planner, normaliser=normaliser,
                             model_dir=normaliser_models or models)
        test = profiles.subset(profiles.held_out)
        if len(test) == 0:
            log(f"evaluate: {planner}: no held-out profiles in the data; skipped")
            continue
        seen = {m: (getattr(p, "manifest", {}) or {}).get("data", {}).get("spec", {}).get(
            "normaliser") for m, p in pols.items()}
        other = sorted(m for m, n in seen.items() if n and n != normaliser)
        if other:
            log(f"evaluate: {planner}: {', '.join(other)} trained with another normaliser "
                f"({', '.join(sorted({seen[m] for m in other}))}) than --normaliser "
                f"{normaliser}; train with the same one for a fair test")
        pols["random"] = RandomStopPolicy(0)
        results[planner] = evaluate(pols, test, ws)
        loaded[planner] = sorted(pols)
        data_info[planner] = {"test_profiles": len(test),
                              "test_workspaces": int(len(set(test.workspace_id.tolist()))),
                              "training_profiles": int((~profiles.held_out).sum())}
        if table2:
            train = profiles.subset(~profiles.held_out)
            tables2[planner] = feature_set_table(train, test)
        log(f"evaluate: {planner}: {len(test)} held-out profiles, {len(pols) + 1} methods")
    if not results:
        raise ValueError("nothing to evaluate (no model files matching held-out data)")
    methods = sorted({m for r in loaded.values() for m in r})
    return {"normaliser": normaliser, "w": ws, "data": [manifest_path(d) for d in data],
            "models": manifest_path(models), "test": data_info, "table3": results,
            "table2": tables2, "summary": {m: summarise(results, m) for m in methods},
            "seconds": round(time.monotonic() - t_start, 1)}


def write_evaluation(ev: dict, json_path: str | None = None, md_path: str | None = None,
                     plot_path: str | None = None, ours: str = "dos", data=None,
                     models=None) -> str:
    """The evaluation's picture, JSON (standard: NaN as null) and report, each where a path is
    given; returns the report (``data`` and ``models`` name them in its header: default the
    evaluation's own)."""
    report, cols = table3_markdown(ev, ours, data=data, models=models)
    if plot_path:
        plot_utilities(nulls_to_nan(ev["table3"]), plot_path, cols)
    if json_path:
        with open(json_path, "w", encoding="utf-8") as f:
            f.write(json.dumps(json.loads(dump_json(finite(ev))), indent=1) + "\n")
    if md_path:
        with open(md_path, "w", encoding="utf-8") as f:
            f.write(report)
    return report
