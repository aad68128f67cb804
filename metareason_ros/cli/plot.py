"""`metareason plot ...`: pictures like the paper's figures (workspaces with paths, profiles)."""
from __future__ import annotations

from metareason_ros.core import defaults

# a scenario setting of this command's own (its reports were made with it), not the planner's
# default running time (core/defaults.py)
SCENARIO_RUNNING_TIME = 2.0


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="pictures: sample workspaces with paths, dataset profiles",
                       description="Write PNG pictures.")
    psub = p.add_subparsers(dest="plot_target", metavar="<target>")
    w = psub.add_parser("workspaces", help="sample workspaces of each distribution with the "
                                           "robot, start, goal, first and final paths")
    w.add_argument("--envs", nargs="+", default=None,
                   help="distributions (default: the five of the meta-reasoning study)")
    w.add_argument("--per-env", type=int, default=3, help="samples per distribution")
    w.add_argument("--planner", default=defaults.PLANNER)
    w.add_argument("--running-time", type=float, default=SCENARIO_RUNNING_TIME,
                   help="seconds of each drawn run (default 2: the figure's scenario)")
    w.add_argument("--seed", type=int, default=0)
    w.add_argument("--out", default="workspaces.png")
    w.set_defaults(func=plot_workspaces)
    r = psub.add_parser("profiles", help="normalised profiles of one workspace's runs")
    r.add_argument("--data", required=True, help="dataset directory (metareason generate)")
    r.add_argument("--workspace", type=int, default=None,
                   help="workspace id (default: the one whose runs jump the most)")
    r.add_argument("--planner", default=None, help="planner (default: the first in the data)")
    r.add_argument("--out", default="profiles.png")
    r.set_defaults(func=plot_profiles)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def plot_workspaces(args) -> int:
    # library imports when the command runs: metareason --help builds every parser
    from metareason_ros.offline.plotting import workspaces_figure

    out = workspaces_figure(args.out, args.envs, args.per_env, args.planner, args.running_time,
                            args.seed)
    print(f"picture: {out}")
    return 0


def plot_profiles(args) -> int:
    from metareason_ros.offline.plotting import profiles_figure

    out = profiles_figure(args.data, args.out, args.workspace, args.planner)
    print(f"picture: {out}")
    return 0
