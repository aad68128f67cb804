"""Argument helpers shared by the subcommands."""
from __future__ import annotations

import argparse
import math

# noqa: F401 (the commands' output)
from metareason_ros.offline.reports import dump_json, emit_json, finite
from metareason_ros.core import defaults
from metareason_ros.core.planning.planner import (ANYTIME_PLANNERS, PlannerSpec, RunConfig,
                                                  guide_for)


def add_planner_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("planner")
    g.add_argument("--planner", default=defaults.PLANNER, choices=ANYTIME_PLANNERS,
                   help="OMPL planner (default: %(default)s)")
    g.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="an OMPL planner parameter, e.g. range=100 (repeatable)")
    g.add_argument("--running-time", type=float, default=defaults.RUNNING_TIME,
                   help="seconds of phase 2 after the first solution (default: %(default)s)")
    g.add_argument("--steps", type=int, default=defaults.STEPS,
                   help="decision steps T; the profile has T + 1 samples (default: %(default)s)")
    g.add_argument("--phase1-time", type=float, default=defaults.PHASE1_TIME,
                   help="seconds allowed to find a first solution (default: %(default)s)")
    g.add_argument("--seed", type=int, default=None, help="OMPL random seed")
    g.add_argument("--guide", choices=("auto", "on", "off"), default=defaults.GUIDE,
                   help="guided sampling near the relaxed 2D route (RRT*, PRM*, Lazy PRM*); "
                        "auto: on for maps of more than 512 x 512 cells (default: %(default)s)")
    g.add_argument("--clock", choices=("wall", "work", "cpu"), default=defaults.CLOCK,
                   help="wall: steady clock; work: planner work, reproducible with --seed; "
                        "cpu: this process's CPU time")
    g.add_argument("--instances", type=int, default=1, metavar="K",
                   help="planner instances on the request, a process each, seeds seed + i; "
                        "the best cost of any at each step (> 1: --clock wall; default 1)")


def add_quality_normaliser_args(p: argparse.ArgumentParser, models_help: str) -> None:
    """--normaliser (what the policies' q is computed with) and --normaliser-models."""
    from metareason_ros.core.normalise.named import names

    p.add_argument("--normaliser", default="ground_truth", choices=names() + ["ground_truth"],
                   help="what the policies' q is computed with (default: %(default)s)")
    p.add_argument("--normaliser-models", default=None, help=models_help)


def planner_from_args(args, workspace=None) -> tuple[PlannerSpec, RunConfig]:
    """The planner and run of the shared options; ``--guide auto`` is resolved on
    ``workspace`` (planner.guide_for)."""
    params = {}
    for item in args.param:
        if "=" not in item:
            raise ValueError(f"--param: expected KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        params[k.strip()] = v.strip()
    return (PlannerSpec(args.planner, params),
            RunConfig(running_time=args.running_time, steps=args.steps,
                      phase1_time=args.phase1_time, seed=args.seed, clock=args.clock,
                      guide=workspace is not None and guide_for(
                          getattr(args, "guide", defaults.GUIDE), workspace)))


FOOTPRINT_HELP = ("robot footprint polygon in metres, robot frame: x0 y0 x1 y1 ... (at least 3 "
                  "vertices). Default: the paper's L shape (40 m x 28 m arms)")


def add_footprint_arg(p: argparse.ArgumentParser, help_text: str = FOOTPRINT_HELP) -> None:
    p.add_argument("--footprint", nargs="+", type=float, default=None, metavar="X Y",
                   help=help_text)


def robot_from_args(args):
    """The --footprint robot, or the L shape; a bad polygon raises FootprintError naming it."""
    from metareason_ros.core.world.robot import Robot

    if getattr(args, "footprint", None) is None:
        return Robot.l_shape()
    return Robot.from_flat(args.footprint, "--footprint")


def pose(text_values, field: str = "pose") -> tuple[float, float, float]:
    """(x, y, yaw) from three numbers; a ValueError names ``field`` (e.g. --start)."""
    try:
        vals = [float(v) for v in text_values]
    except (TypeError, ValueError):
        vals = []
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        shown = (" ".join(map(str, text_values)) if isinstance(text_values, (list, tuple))
                 else repr(text_values))
        raise ValueError(f"{field}: expected three finite numbers X Y YAW, got {shown}")
    return tuple(vals)
