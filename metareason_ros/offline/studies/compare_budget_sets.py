"""The 5 s model set against the 1 s set on the same held-out 5 s profiles.

Reads the two `metareason evaluate --json` files `scripts/budget_models.sh` writes and prints,
per (planner, w) cell and on the mean over cells, each set's mean utility of a method and its G
against the 5 s set's fixed time (the same oracle, the same test profiles), as markdown and JSON.

    .venv/bin/python -m metareason_ros.offline.studies.compare_budget_sets \\
        reports/budget5_models_5s.json reports/budget5_models_1s.json --methods dos model_based \\
        --json reports/budget5_models.json
"""
import argparse
import json

import numpy as np

from metareason_ros.offline.evaluation.scoring import gap_closed


def compare(five: dict, one: dict, methods) -> dict:
    cells, rows = {}, {m: {"5s": [], "1s": []} for m in methods}
    for planner, per_w in five["table3"].items():
        for w, r5 in per_w.items():
            r1 = one["table3"][planner][w]
            assert r1["oracle"]["n"] == r5["oracle"]["n"], (planner, w, "not the same test set")
            base, oracle = r5["fixed_time"]["mean"], r5["oracle"]["mean"]
            cell = {"oracle_U": oracle, "fixed_time_5s_U": base,
                    "fixed_time_1s_U": r1["fixed_time"]["mean"], "n": r5["oracle"]["n"]}
            for m in methods:
                for tag, r in (("5s", r5), ("1s", r1)):
                    if m in r:
                        u = r[m]["mean"]
                        cell[f"{m}_{tag}_U"] = u
                        cell[f"{m}_{tag}_G"] = gap_closed(u, base, oracle)
                        cell[f"{m}_{tag}_mean_stop_step"] = r[m]["mean_stop_step"]
                        rows[m][tag].append(cell[f"{m}_{tag}_G"])
            cells[f"{planner} w={w}"] = cell
    mean = {m: {tag: float(np.nanmean(v)) if v else None for tag, v in d.items()}
            for m, d in rows.items()}
    return {"cells": cells, "mean_G_vs_5s_fixed_time": mean}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("five", help="evaluate JSON of the 5 s set")
    ap.add_argument("one", help="evaluate JSON of the 1 s set on the same data")
    ap.add_argument("--methods", nargs="+", default=["dos"])
    ap.add_argument("--json", help="write the comparison here")
    a = ap.parse_args(argv)
    out = compare(json.load(open(a.five)), json.load(open(a.one)), a.methods)
    print("| cell | " + " | ".join(f"{m} 5 s set: U / G | {m} 1 s set: U / G"
                                     for m in a.methods) + " | oracle U |")
    print("|---|" + "---|---|" * len(a.methods) + "---|")
    for name, c in out["cells"].items():
        nan = float("nan")
        parts = [f"{c.get(f'{m}_{t}_U', nan):.3f} / {c.get(f'{m}_{t}_G', nan):.2f}"
                 for m in a.methods for t in ("5s", "1s")]
        print(f"| {name} | " + " | ".join(parts) + f" | {c['oracle_U']:.3f} |")
    for m, d in out["mean_G_vs_5s_fixed_time"].items():
        print(f"\nmean G of {m} against the 5 s fixed time: 5 s set {d['5s']:.3f}, 1 s set "
              f"{d['1s']:.3f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
