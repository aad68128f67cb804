"""`metareason evaluate`: the paper's Tables III and II on held-out workspaces, and a picture."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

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


def _policy_dir(models):
    sub = os.path.join(models, "policies")
    return sub if os.path.isdir(sub) else models


def run(args) -> int:
    from metareason_ros.offline.evaluation.scoring import (evaluate, feature_set_table,
                                                           markdown_table, markdown_table2,
                                                           plot_utilities, summarise)
    from metareason_ros.core.modelfiles import manifest_path
    from metareason_ros.offline.training.profilesets import load_many
    from metareason_ros.core.policies.registry import METHODS, load_policy_for
    from metareason_ros.core.policies.simple import RandomStopPolicy

    t_start = time.monotonic()
    for w in args.w:  # U = w q - (1 - w) t: a trained policy serves 0 < w < 1 only
        if not 0.0 < w < 1.0:
            raise ValueError(f"--w: each trade-off must lie strictly between 0 and 1, got {w:g}")
    pdir = _policy_dir(args.models)
    if not os.path.isdir(pdir):
        raise ValueError(f"--models: {args.models} is not a directory")
    planners = args.planner or sorted(d for d in os.listdir(pdir)
                                      if os.path.isdir(os.path.join(pdir, d)))
    if not planners:
        raise ValueError(f"--models: no <planner>/ folders of model files in {pdir}")
    results, table2, loaded, data_info = {}, {}, {}, {}
    for planner in planners:
        pols = {}
        for m in METHODS:
            try:
                pols[m] = load_policy_for(pdir, m, planner)
            except FileNotFoundError:
                continue
        if not pols:
            print(f"evaluate: no model files for {planner} in {pdir}; skipped", file=sys.stderr)
            continue
        if "fixed_time" not in pols:
            print(f"evaluate: {planner}: no fixed_time model, G vs fixed time is n/a",
                  file=sys.stderr)
        data = load_many(args.data, planner=planner, normaliser=args.normaliser,
                         model_dir=args.normaliser_models or args.models)
        test = data.subset(data.held_out)
        if len(test) == 0:
            print(f"evaluate: {planner}: no held-out profiles in the data; skipped",
                  file=sys.stderr)
            continue
        seen = {m: (getattr(p, "manifest", {}) or {}).get("data", {}).get("spec", {}).get(
            "normaliser") for m, p in pols.items()}
        other = sorted(m for m, n in seen.items() if n and n != args.normaliser)
        if other:
            print(f"evaluate: {planner}: {', '.join(other)} trained with another normaliser "
                  f"({', '.join(sorted({seen[m] for m in other}))}) than --normaliser "
                  f"{args.normaliser}; train with the same one for a fair test",
                  file=sys.stderr)
        pols["random"] = RandomStopPolicy(0)
        results[planner] = evaluate(pols, test, args.w)
        loaded[planner] = sorted(pols)
        data_info[planner] = {"test_profiles": len(test),
                              "test_workspaces": int(len(set(test.workspace_id.tolist()))),
                              "training_profiles": int((~data.held_out).sum())}
        if not args.no_table2:
            train = data.subset(~data.held_out)
            table2[planner] = feature_set_table(train, test)
        print(f"evaluate: {planner}: {len(test)} held-out profiles, "
              f"{len(pols) + 1} methods", file=sys.stderr)
    if not results:
        raise ValueError("nothing to evaluate (no model files matching held-out data)")
    methods = sorted({m for r in loaded.values() for m in r})
    summary = {m: summarise(results, m) for m in methods}
    out = {"normaliser": args.normaliser, "w": args.w,
           "data": [manifest_path(d) for d in args.data], "models": manifest_path(args.models),
           "test": data_info, "table3": results, "table2": table2, "summary": summary,
           "seconds": round(time.monotonic() - t_start, 1)}
    order = ["oracle", args.ours] + [m for m in ("model_based", "mlp", "rnn", "fixed_time",
                                                  "best_fixed_time", "fixed_quality",
                                                  "cost_convergence_default",
                                                  "cost_convergence_tuned", "projection",
                                                  "random") if m != args.ours]
    cols = [m for m in order if m in methods or m == "oracle"]
    lines = ["# Stopping policies on held-out workspaces", "",
             f"Normaliser seen by the policies: {args.normaliser}. Data: "
             + ", ".join(args.data) + f". Models: {args.models}.", "",
             "## Summary: mean G over the (planner, w) cells", "",
             "| method | cells | mean G vs fixed time | mean G, cells with a clear oracle gain "
             "| mean G vs best fixed time | cells below fixed time (paired difference's 95% CI "
             "below 0) |", "|---|---|---|---|---|---|"]
    for m in cols:
        if m == "oracle":
            continue
        s = summary[m]
        lines.append(f"| {m} | {s['cells']} | {s['mean_G_fixed_time']:.3f} | "
                     f"{s['mean_G_fixed_time_clear_cells']:.3f} ({s['clear_cells']} cells) | "
                     f"{s['mean_G_best_fixed_time']:.3f} | "
                     f"{', '.join(s['cells_below_fixed_time']) or 'none'} |")
    lines += ["", "A cell has a clear oracle gain when the oracle's paired gain over fixed time "
              "has a 95% interval (clustered by workspace) above 0; elsewhere G is mostly noise.",
              ""]
    lines += ["", "## Table III: mean utility ± 95% CI (G vs fixed time / vs best fixed time)",
              "", markdown_table(results, cols), ""]
    lines += ["Test sets: " + "; ".join(f"{p}: {d['test_profiles']} profiles from "
                                        f"{d['test_workspaces']} workspaces"
                                        for p, d in data_info.items()), ""]
    if table2:
        lines += ["## Table II: transition models per feature set", "",
                  markdown_table2(table2), ""]
    report = "\n".join(lines)
    if args.plot:
        plot_utilities(results, args.plot, cols)
    if args.json:
        from metareason_ros.offline.reports import dump_json, finite

        with open(args.json, "w", encoding="utf-8") as f:
            f.write(json.dumps(json.loads(dump_json(finite(out))), indent=1) + "\n")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(report + "\n")
    print(report)
    return 0


