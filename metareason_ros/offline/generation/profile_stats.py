"""Do the recorded profiles follow the planner or a schedule? Per dataset and planner.

    .venv/bin/python -m metareason_ros.offline.generation.profile_stats \\
        data/published/{two_passages,forest,maze,bugtrap,rooms}

For the runs as `load_dataset` reads them (a planner's complete rerun replaces its original
runs): the share of improvements that fall on multiples of 16 steps (chance: 1/16), and the
share of runs whose first improvement falls on the most common step >= 2 (the targets: <= 10%
and <= 30%). ``--original`` reads the original runs, ignoring reruns.
"""
import argparse
import json
from collections import Counter

import numpy as np

from metareason_ros.offline.generation import datasets


def stats(ds) -> dict:
    out = {}
    for p in sorted(set(ds.planner)):
        c = ds.costs[(ds.planner == p) & ds.ok]
        imp = np.diff(c, axis=1) < -1e-9
        steps = np.nonzero(imp)[1] + 1
        first = [int(np.argmax(r)) + 1 for r in imp if r.any()]
        top = Counter(s for s in first if s >= 2).most_common(1)
        out[p] = {"runs": int(len(c)), "improvements": int(len(steps)),
                  "on_multiples_of_16": round(float(np.mean(steps % 16 == 0)), 4),
                  "first_improvement_top_step": top[0][0] if top else None,
                  "first_improvement_top_share": round(top[0][1] / len(first), 4) if top else None}
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="+")
    ap.add_argument("--original", action="store_true", help="ignore reruns")
    args = ap.parse_args(argv)
    out = {}
    for path in args.data:
        if args.original:
            m = datasets.read_manifest(path)
            m.pop("reruns", None)
            orig = datasets.read_manifest
            datasets.read_manifest = lambda p, _m=m, _o=orig: _m if p == path else _o(p)
            try:
                ds = datasets.load_dataset(path)
            finally:
                datasets.read_manifest = orig
        else:
            ds = datasets.load_dataset(path)
        reruns = {k: v.get("status") for k, v in (ds.spec.get("reruns") or {}).items()}
        out[path] = {"reruns": reruns, "planners": stats(ds)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
