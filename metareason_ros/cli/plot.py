"""`metareason plot ...`: pictures like the paper's figures (workspaces with paths, profiles)."""
from __future__ import annotations

import numpy as np

MAIN_ENVS = ("two_passages", "forest", "maze", "bugtrap", "rooms")


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="pictures: sample workspaces with paths, dataset profiles",
                       description="Write PNG pictures.")
    psub = p.add_subparsers(dest="plot_target", metavar="<target>")
    w = psub.add_parser("workspaces", help="sample workspaces of each distribution with the "
                                           "robot, start, goal, first and final paths")
    w.add_argument("--envs", nargs="+", default=None,
                   help="distributions (default: the five of the meta-reasoning study)")
    w.add_argument("--per-env", type=int, default=3, help="samples per distribution")
    w.add_argument("--planner", default="RRTstar")
    w.add_argument("--running-time", type=float, default=2.0)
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
    from metareason_ros.offline.generation import distributions
    from metareason_ros.offline.generation.datasets import derive_seed
    from metareason_ros.core.planning.planner import (PlannerSpec, PlanningContext, RunConfig,
                                                      StopHandle)
    from metareason_ros.offline.plotting import _pyplot, draw_workspace
    from metareason_ros.core.world.robot import Robot

    if args.per_env < 1:
        raise ValueError(f"--per-env: must be >= 1, got {args.per_env}")
    envs = args.envs or [e for e in MAIN_ENVS if e in distributions.DISTRIBUTIONS]
    plt = _pyplot()
    fig, axes = plt.subplots(len(envs), args.per_env, squeeze=False,
                             figsize=(3.6 * args.per_env, 3.6 * len(envs)))
    robot = Robot.l_shape()
    for r, env in enumerate(envs):
        for c in range(args.per_env):
            pr = distributions.sample(env, derive_seed(args.seed, r, c))
            ctx = PlanningContext(pr.workspace, robot)
            cfg = RunConfig(running_time=args.running_time, seed=derive_seed(args.seed, c),
                            clock="work")
            # Same seed and the work clock: the stopped run's path is the full run's first one.
            stop = StopHandle()
            first = ctx.plan(pr.start, pr.goal, PlannerSpec(args.planner), cfg, stop=stop,
                             on_first_solution=lambda cost: stop.stop("first"))
            final = ctx.plan(pr.start, pr.goal, PlannerSpec(args.planner), cfg)
            ax = axes[r][c]
            draw_workspace(ax, pr.workspace, robot, final.path, pr.start, pr.goal,
                           first_path=first.path, n_footprints=0)
            title = f"{env} #{c}"
            if final.profile is not None:
                title += f": {final.profile.first_cost:.0f} -> {final.profile.final_cost:.0f}"
            ax.set_title(title, fontsize=9)
            ax.legend().remove()
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    plt.close(fig)
    print(f"picture: {args.out}")
    return 0


def plot_profiles(args) -> int:
    from metareason_ros.offline.generation.datasets import load_dataset
    from metareason_ros.offline.plotting import _pyplot
    from metareason_ros.core.planning.profile import normalised_time, quality

    try:
        ds = load_dataset(args.data)
    except ValueError as exc:  # DatasetError: name the option it came from
        raise ValueError(f"--data: {exc}") from exc
    ok = ds.ok & (ds.planner == (args.planner or ds.planner[0]))
    if not ok.any():
        raise ValueError(f"--data {args.data!r}: no successful runs to plot")
    wid = args.workspace
    if wid is None:  # the workspace whose runs jump the most: largest mean total q gain spread
        ids = np.unique(ds.workspace_id[ok])
        spread = [np.std(ds.final_cost[ok & (ds.workspace_id == i)]) /
                  np.mean(ds.costs[ok & (ds.workspace_id == i), 0]) for i in ids]
        wid = int(ids[int(np.argmax(spread))])
    rows = ok & (ds.workspace_id == wid)
    if not rows.any():
        raise ValueError(f"--workspace {wid}: no successful runs of that workspace")
    costs = ds.costs[rows]
    q = quality(costs, costs[:, 0], ds.optimum[rows], levels=None)
    t = normalised_time(ds.steps)
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for k in range(len(costs)):
        a1.step(t * ds.running_time, costs[k], where="post", lw=1, alpha=0.8)
        a2.step(t, q[k], where="post", lw=1, alpha=0.8)
    a1.axhline(ds.optimum[rows][0], color="k", ls=":", lw=1, label="reference optimum")
    a1.set_xlabel("time since first solution [s]")
    a1.set_ylabel("best path cost")
    a1.legend(fontsize=8)
    a2.set_xlabel("normalised time t")
    a2.set_ylabel("normalised quality q")
    a2.set_ylim(-0.02, 1.02)
    dist = ds.workspaces[wid]["distribution"]
    fig.suptitle(f"{dist} workspace {wid}: {len(costs)} runs of {ds.planner[rows][0]}",
                 fontsize=10)
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    plt.close(fig)
    print(f"picture: {args.out}")
    return 0
