"""How far each training distribution's dataset is from the published-size targets: per
(distribution, planner), the solved training and held-out profiles and the held-out workspaces
(the content-hash split every model and evaluation share), against 1,000 / 250 / 50. JSON out,
one line per distribution on stderr. Works on a dataset that is still growing.

    .venv/bin/python -m metareason_ros.offline.generation.dataset_sizes [--data data/published] \\
        [--envs forest,maze]

Exit status 0 when every listed distribution meets all three targets, 1 otherwise (a growth
driver can loop on it).
"""
import argparse
import json
import os
import sys

import numpy as np

from metareason_ros.offline.generation.datasets import load_dataset
from metareason_ros.offline.generation.distributions import TRAINING_DISTRIBUTIONS

TARGETS = {"training_profiles": 1000, "held_out_profiles": 250, "held_out_workspaces": 50}


def sizes(path: str) -> dict:
    """Per planner: solved training / held-out profiles and held-out workspaces of one dataset."""
    ds = load_dataset(path, require_complete=False)
    held = ds.held_out_mask()
    out = {"workspaces": len(ds.workspaces),
           "held_out_workspaces_all": int(len(np.unique(ds.workspace_id[held]))),
           "planners": {}}
    for p in sorted(set(ds.planner.tolist())):
        m = (ds.planner == p) & ds.ok
        row = {"training_profiles": int((m & ~held).sum()),
               "held_out_profiles": int((m & held).sum()),
               "held_out_workspaces": int(len(np.unique(ds.workspace_id[m & held])))}
        row["meets"] = all(row[k] >= v for k, v in TARGETS.items())
        out["planners"][p] = row
    out["meets"] = bool(out["planners"]) and all(r["meets"] for r in out["planners"].values())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="data/published", help="dataset root (one dir per env)")
    ap.add_argument("--envs", default=",".join(TRAINING_DISTRIBUTIONS),
                    help="comma-separated envs")
    args = ap.parse_args(argv)
    result = {"targets": TARGETS, "distributions": {}}
    for env in [e for e in args.envs.split(",") if e]:
        path = os.path.join(args.data, env)
        if not os.path.isdir(path):
            print(f"{path}: no dataset; generate it with scripts/generate_datasets.sh",
                  file=sys.stderr)
            return 2
        s = sizes(path)
        result["distributions"][env] = s
        worst = {k: min(r[k] for r in s["planners"].values()) for k in TARGETS}
        print(f"{env}: {s['workspaces']} workspaces, least over planners "
              + ", ".join(f"{k} {worst[k]}/{v}" for k, v in TARGETS.items())
              + ("  MEETS" if s["meets"] else ""), file=sys.stderr)
    result["meets"] = all(s["meets"] for s in result["distributions"].values())
    print(json.dumps(result, indent=1))
    return 0 if result["meets"] else 1


if __name__ == "__main__":
    sys.exit(main())
