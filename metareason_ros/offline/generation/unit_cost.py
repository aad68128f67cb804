"""Where one dataset workspace's compute goes: sampling the problem, building its C-space map,
each reference run, one profile run per planner (process seconds, JSON out). It tells what a
larger dataset costs and which part to shrink: the references are paid once per workspace, the
profile runs once per run.

    .venv/bin/python -m metareason_ros.offline.generation.unit_cost \\
        [--data data/published/forest] [--index 400]

The dataset's own spec is used (its references, running time and clock); ``--index`` picks a
workspace the dataset does not hold yet, so nothing is written.
"""
import argparse
import json
import time

from metareason_ros.core.planning.planner import PlannerSpec, PlanningContext
from metareason_ros.offline.generation import distributions
from metareason_ros.offline.generation.datasets import (GenerateSpec, derive_seed,
                                                        profile_run_config, read_manifest,
                                                        reference_run_config)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="data/published/forest", help="a dataset directory")
    ap.add_argument("--index", type=int, default=400, help="workspace index to plan")
    args = ap.parse_args(argv)
    spec = GenerateSpec.from_dict(read_manifest(args.data)["spec"])
    out = {"data": args.data, "index": args.index}

    def timed(name, fn):
        t = time.process_time()
        value = fn()
        out[name] = round(time.process_time() - t, 2)
        return value

    robot = spec.robot()
    problem = timed("sample_s", lambda: distributions.sample(
        spec.env, derive_seed(spec.seed, args.index), robot=robot))
    ctx = timed("cspace_s", lambda: PlanningContext(problem.workspace, robot))
    for p in spec.reference.planners:
        timed(f"reference_{p}_s", lambda: ctx.plan(problem.start, problem.goal, PlannerSpec(p),
                                                    reference_run_config(spec, 1)))
    for p in spec.planners:
        timed(f"run_{p}_s", lambda: ctx.plan(problem.start, problem.goal,
                                              PlannerSpec(p, spec.params),
                                              profile_run_config(spec, 1)))
    refs = sum(v for k, v in out.items() if k.startswith("reference_"))
    runs = sum(v for k, v in out.items() if k.startswith("run_"))
    out["per_workspace_s"] = round(out["sample_s"] + out["cspace_s"] + refs
                                   + spec.runs_per_workspace * runs, 1)
    out["references_share"] = round(refs / out["per_workspace_s"], 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
