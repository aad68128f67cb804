"""How the stored optima of the published datasets were obtained and how often runs beat them.

    .venv/bin/python scripts/optimum_stats.py data/published/{two_passages,forest,maze,bugtrap,rooms}

Per dataset (and planner): the share of workspaces whose optimum came from the lattice search
(reference_source), the lattice's median gain over the sampling references, and the share of
runs whose final cost beats the stored optimum by more than 0.5% (the target is <= 1%), with
the same figure against the sampling references alone.
"""
import argparse
import json

import numpy as np

from metareason_ros.core.datasets import load_dataset


def stats(path: str) -> dict:
    ds = load_dataset(path)
    ws = ds.workspaces
    src = [w.get("reference_source", "sampling") for w in ws.values()]
    lat = [w for w in ws.values() if "sampling_optimum" in w]
    gain = [100 * (w["sampling_optimum"] - w["reference_optimum"]) / w["sampling_optimum"]
            for w in lat if np.isfinite(w["sampling_optimum"])]
    out = {"workspaces": len(ws), "relabelled": len(lat),
           "from_lattice": int(sum(s == "lattice" for s in src)),
           "lattice_gain_pct_median": round(float(np.median(gain)), 2) if gain else None,
           "lattice_gain_pct_max": round(float(np.max(gain)), 2) if gain else None,
           "planners": {}}
    stored = np.array([ws[i]["reference_optimum"] for i in ds.workspace_id])
    sampling = np.array([ws[i].get("sampling_optimum", ws[i]["reference_optimum"])
                         for i in ds.workspace_id])
    for p in sorted(set(ds.planner)):
        m = (ds.planner == p) & ds.ok
        f = ds.final_cost[m]
        out["planners"][p] = {
            "runs": int(m.sum()),
            "beat_stored_by_0.5pct": round(float(np.mean(f < stored[m] * 0.995)), 4),
            "beat_sampling_by_0.5pct": round(float(np.mean(f < sampling[m] * 0.995)), 4),
            "mean_q_end_vs_stored": round(float(np.mean(np.clip(
                (ds.costs[m, 0] - f) / np.maximum(ds.costs[m, 0] - stored[m], 1e-9), 0, 1))),
                3)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="+")
    args = ap.parse_args()
    print(json.dumps({p: stats(p) for p in args.data}, indent=1))


if __name__ == "__main__":
    main()
