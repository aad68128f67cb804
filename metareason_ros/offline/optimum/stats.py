"""How the stored optima of the published datasets were obtained and how often runs beat them.

    .venv/bin/python -m metareason_ros.offline.optimum.stats \\
        data/published/{two_passages,forest,maze,bugtrap,rooms}

Per dataset (and planner): the lattice method the stored optima come from, what each method
searched, how the stored optimum moved where a newer method replaced an older one, the share of
workspaces whose optimum came from the lattice search (reference_source), the lattice's median
gain over the sampling references, and the share of
runs whose final cost beats the stored optimum by more than 0.5% (the target is <= 1%), with
the same figure against the sampling references alone; the mean q at the end of the budget
(against the scoring optimum, Q = 30 levels) and the oracle's mean utility over w = 0.8, 0.6,
0.4, 0.2 scored against the leave-one-out scoring optimum and against the stored optimum.
"""
import argparse
import json

import numpy as np

from metareason_ros.core.planning.profile import normalised_time, quality, utility
from metareason_ros.offline.generation.datasets import (combined_optimum, load_dataset,
                                                        read_manifest, read_optima,
                                                        searched_optima)

W = (0.8, 0.6, 0.4, 0.2)


def method_change(path: str, ws: dict) -> dict:
    """Per other lattice method that searched a dataset's workspaces ("A -> B", B the method
    read): how the stored optimum (the lattice combined with the sampling references) read
    differs from the one A gives: "lower" counts the workspaces where B's is lower. Before a
    relabel covers a dataset, A is the newer method and "higher" says where it would lower it."""
    read = read_optima(path)
    out = {}
    for wid, results in searched_optima(path).items():
        now = read.get(wid)
        if now is None or wid not in ws:
            continue
        row = {"reference_optimum": ws[wid].get("sampling_optimum",
                                                ws[wid]["reference_optimum"])}
        new = combined_optimum(row, now)[0]
        for method, old in results.items():
            if method != now.get("method"):
                change = 100 * (new - combined_optimum(row, old)[0]) / new
                out.setdefault(f"{method} -> {now.get('method')}", []).append(change)
    return {k: {"workspaces": len(v), "lower": int(sum(c < -1e-9 for c in v)),
                "higher": int(sum(c > 1e-9 for c in v)),
                "median_drop_pct_where_lower": round(float(-np.median([c for c in v
                                                                      if c < -1e-9])), 3)
                if any(c < -1e-9 for c in v) else 0.0,
                "max_drop_pct": round(float(-min(v)), 3), "max_rise_pct": round(float(max(v)), 3)}
            for k, v in out.items()}


def stats(path: str) -> dict:
    ds = load_dataset(path)
    ws = ds.workspaces
    src = [w.get("reference_source", "sampling") for w in ws.values()]
    lat = [w for w in ws.values() if "sampling_optimum" in w]
    gain = [100 * (w["sampling_optimum"] - w["reference_optimum"]) / w["sampling_optimum"]
            for w in lat if np.isfinite(w["sampling_optimum"])]
    entry = read_manifest(path).get("optimum", {})
    out = {"workspaces": len(ws), "relabelled": len(lat),
           "method": entry.get("method"), "searched": entry.get("searched"),
           "method_change": method_change(path, ws),
           "from_lattice": int(sum(s == "lattice" for s in src)),
           "lattice_gain_pct_median": round(float(np.median(gain)), 2) if gain else None,
           "lattice_gain_pct_max": round(float(np.max(gain)), 2) if gain else None,
           "planners": {}}
    stored = np.array([ws[i]["reference_optimum"] for i in ds.workspace_id])
    sampling = np.array([ws[i].get("sampling_optimum", ws[i]["reference_optimum"])
                         for i in ds.workspace_id])

    def oracle_u(mask, optimum):
        q = quality(ds.costs[mask], ds.costs[mask, 0], optimum)
        u = utility(q, normalised_time(ds.steps), np.array(W)[:, None, None])
        return float(np.nanmax(u, axis=-1).mean())

    for p in sorted(set(ds.planner)):
        m = (ds.planner == p) & ds.ok
        f = ds.final_cost[m]
        q_end = quality(ds.costs[m], ds.costs[m, 0], ds.optimum[m])[:, -1]
        out["planners"][p] = {
            "runs": int(m.sum()),
            "beat_stored_by_0.5pct": round(float(np.mean(f < stored[m] * 0.995)), 4),
            "beat_sampling_by_0.5pct": round(float(np.mean(f < sampling[m] * 0.995)), 4),
            "mean_q_end": round(float(np.mean(q_end)), 3),
            "oracle_mean_U_scoring_optimum": round(oracle_u(m, ds.optimum[m]), 4),
            "oracle_mean_U_stored_optimum": round(oracle_u(m, stored[m]), 4)}
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="+")
    args = ap.parse_args(argv)
    print(json.dumps({p: stats(p) for p in args.data}, indent=1))


if __name__ == "__main__":
    main()
