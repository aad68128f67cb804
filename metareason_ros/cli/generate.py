"""`metareason generate`: datasets of performance profiles, on a process pool or Ray."""
from __future__ import annotations

from metareason_ros.core import defaults
from metareason_ros.cli.common import FOOTPRINT_HELP, add_footprint_arg, dump_json, robot_from_args


def add_parser(sub) -> None:
    p = sub.add_parser(
        "generate", help="generate a dataset of performance profiles (resumable; pool or Ray)",
        description="Sample workspaces from a distribution, obtain each one's reference optimum "
                    "from dedicated long runs, and record K profile runs per workspace into "
                    "sharded Parquet under --out. Rerunning the same command after an "
                    "interruption (even SIGKILL) completes the dataset: every planned run ends up "
                    "present exactly once.")
    p.add_argument("--env", required=True,
                   help="distribution name (two_passages, forest, maze, bugtrap, rooms, "
                        "predictor_1..3) or map:PATH.yaml for your own map_server map")
    p.add_argument("--planner", required=True,
                   help="OMPL planner, e.g. RRTstar, or several separated by commas "
                        "(RRTstar,PRMstar,LazyPRMstar): each workspace and its reference runs "
                        "then serve all of them")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="OMPL planner parameter (repeatable)")
    p.add_argument("--workspaces", type=int, required=True, help="number of workspaces")
    p.add_argument("--runs-per-workspace", type=int, default=5,
                   help="profile runs per workspace (default: %(default)s)")
    p.add_argument("--running-time", type=float, required=True,
                   help="seconds of phase 2 per run")
    p.add_argument("--steps", type=int, default=defaults.STEPS,
                   help="decision steps T (default: %(default)s)")
    p.add_argument("--phase1-time", type=float, default=5.0,
                   help="seconds allowed for the first solution (default: 5)")
    p.add_argument("--seed", type=int, default=0, help="dataset seed (default: 0)")
    p.add_argument("--clock", choices=("work", "wall"), default=defaults.DATASET_CLOCK,
                   help="work (default): time in planner work, reproducible with --seed; "
                        "wall: the steady clock")
    p.add_argument("--reference-planners", nargs="+", default=["RRTstar", "BITstar"],
                   help="planners of the long reference runs (default: RRTstar BITstar)")
    p.add_argument("--reference-seeds", type=int, default=1,
                   help="seeds per reference planner (default: 1)")
    p.add_argument("--reference-time", type=float, default=None,
                   help="seconds per reference run (default: 4 x --running-time)")
    p.add_argument("--reference-tolerance", type=float, default=0.01,
                   help="converged when the best two reference runs agree within this "
                        "relative gap (default: 0.01)")
    p.add_argument("--no-lattice-optimum", action="store_true",
                   help="skip the lattice optimum search of each workspace (the stored optimum "
                        "is then the reference runs' best; `metareason optimum` adds it later)")
    p.add_argument("--no-events", action="store_true",
                   help="keep only the T + 1 samples per run, not its improvement events "
                        "(which derive the profiles of every shorter budget from one run)")
    from metareason_ros.core.planning.planner import WORK_MODEL, WORK_MODELS

    p.add_argument("--work-model", choices=sorted(WORK_MODELS), default=WORK_MODEL,
                   help=f"work clock model: {WORK_MODEL} (default) stays proportional to CPU "
                        "time at every budget; the older ones only to grow datasets recorded "
                        "on them")
    add_footprint_arg(p, FOOTPRINT_HELP + ", sized for the built-in distributions; another "
                         "footprint needs --env map:PATH.yaml. Give the nodes the same one "
                         "(their `footprint` parameter)")
    p.add_argument("--out", required=True, help="dataset directory")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: all cores)")
    p.add_argument("--ray", default=None, metavar="auto|ADDRESS",
                   help="run as Ray tasks: 'auto' starts a local Ray, an address joins a cluster")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def spec_from_args(args):
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.generation.datasets import GenerateSpec, ReferenceSpec

    params = {}
    for item in args.param:
        k, _, v = item.partition("=")
        if not _:
            raise ValueError(f"--param: expected KEY=VALUE, got {item!r}")
        params[k.strip()] = v.strip()
    ref_time = args.reference_time or 4.0 * args.running_time
    footprint = None
    if args.footprint is not None:
        footprint = robot_from_args(args).footprint.tolist()
    return GenerateSpec(footprint=footprint, env=args.env, planner=args.planner, params=params,
                        workspaces=args.workspaces, runs_per_workspace=args.runs_per_workspace,
                        running_time=args.running_time, steps=args.steps,
                        phase1_time=args.phase1_time, seed=args.seed, clock=args.clock,
                        work_model=args.work_model, events=not args.no_events,
                        reference=ReferenceSpec(tuple(args.reference_planners),
                                                args.reference_seeds, ref_time,
                                                args.reference_tolerance,
                                                lattice=not args.no_lattice_optimum))


def run(args) -> int:
    from metareason_ros.offline.generation.dataset_jobs import generate_with_report

    spec = spec_from_args(args)
    out, text = generate_with_report(spec, args.out, workers=args.workers, ray=args.ray,
                                     progress=not args.no_progress)
    print(dump_json(out) if args.json else text)
    return 0
