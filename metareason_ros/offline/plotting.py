"""Pictures people would rather look at than read: the map with the path, and the profile.

Also the pictures of `metareason plot`: sample workspaces of each distribution with their first
and final paths, and one workspace's profiles from a dataset.
"""
from __future__ import annotations

import numpy as np

from metareason_ros.core.planning.planner import (PlannerSpec, PlanningContext, RunConfig,
                                                  StopHandle)
from metareason_ros.core.planning.profile import normalised_time, quality
from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.offline.generation import distributions
from metareason_ros.offline.generation.datasets import derive_seed, load_dataset
from metareason_ros.core.world.collision import interpolate_se2

MAIN_ENVS = ("two_passages", "forest", "maze", "bugtrap", "rooms")


def _pyplot():
    import matplotlib  # matplotlib: ~0.55 s with pyplot, only when plotting

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: ~0.55 s with pyplot, only when plotting

    return plt


def draw_workspace(ax, ws: Workspace, robot: Robot | None = None, path=None, start=None,
                   goal=None, first_path=None, n_footprints: int = 8) -> None:
    """Map (occupied black), optional first path (grey), path (blue) with robot footprints."""
    xmin, ymin, xmax, ymax = ws.bounds
    ax.imshow(ws.occupied, origin="lower", cmap="Greys", extent=(xmin, xmax, ymin, ymax),
              vmin=0, vmax=1, interpolation="nearest")
    if first_path is not None and len(first_path) > 1:
        ax.plot(first_path[:, 0], first_path[:, 1], "-", color="0.6", lw=1.2, label="first path")
    if path is not None and len(path) > 1:
        ax.plot(path[:, 0], path[:, 1], "-", color="tab:blue", lw=1.8, label="path")
        if robot is not None:
            dense = np.vstack([interpolate_se2(a, b, 2.0, 0.05) for a, b in
                               zip(path[:-1], path[1:])])
            for pose in dense[np.linspace(0, len(dense) - 1, n_footprints).astype(int)]:
                poly = robot.transformed(*pose)
                ax.fill(poly[:, 0], poly[:, 1], color="tab:blue", alpha=0.15, lw=0)
    for pose, colour, label in ((start, "tab:green", "start"), (goal, "tab:red", "goal")):
        if pose is None:
            continue
        if robot is not None:
            poly = robot.transformed(*pose)
            ax.fill(poly[:, 0], poly[:, 1], color=colour, alpha=0.6, lw=0)
        ax.plot(pose[0], pose[1], "o", color=colour, ms=5, label=label)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper right", fontsize=7)


def draw_profile(ax, profile, stop_step: int | None = None, stop_label: str = "stop") -> None:
    """Best cost over time since the first solution, decision steps as dots, stop marked."""
    t = profile.times
    ok = np.isfinite(profile.costs)
    ax.step(t[ok], profile.costs[ok], where="post", color="tab:blue", lw=1.5)
    ax.plot(t[ok], profile.costs[ok], ".", color="tab:blue", ms=2)
    if stop_step is not None and np.isfinite(profile.costs[stop_step]):
        ax.axvline(t[stop_step], color="tab:red", ls="--", lw=1)
        ax.plot(t[stop_step], profile.costs[stop_step], "o", color="tab:red", label=stop_label)
        ax.legend(fontsize=7)
    ax.set_xlabel("time since first solution [s]")
    ax.set_ylabel("best path cost")
    ax.set_title(f"{profile.planner}: {profile.steps + 1} decision steps", fontsize=9)
    ax.grid(alpha=0.3)


def plan_figure(out_png: str, ws: Workspace, robot: Robot, result, start, goal,
                title: str = "", stop_step: int | None = None) -> str:
    """Write a two-panel PNG: the map with the path, and the performance profile."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1, 1.2]})
    draw_workspace(axes[0], ws, robot, result.path, start, goal)
    if result.profile is not None:
        draw_profile(axes[1], result.profile,
                     result.profile.stop_step if stop_step is None else stop_step)
    else:
        axes[1].text(0.5, 0.5, "no solution", ha="center", va="center")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def workspaces_figure(out: str, envs, per_env: int, planner: str, running_time: float,
                      seed: int) -> str:
    """``per_env`` sample workspaces of each distribution of ``envs`` (None: those of
    MAIN_ENVS there are) with the robot, start, goal, first and final paths, written to
    ``out``."""
    if per_env < 1:
        raise ValueError(f"--per-env: must be >= 1, got {per_env}")
    envs = envs or [e for e in MAIN_ENVS if e in distributions.DISTRIBUTIONS]
    plt = _pyplot()
    fig, axes = plt.subplots(len(envs), per_env, squeeze=False,
                             figsize=(3.6 * per_env, 3.6 * len(envs)))
    robot = Robot.l_shape()
    for r, env in enumerate(envs):
        for c in range(per_env):
            pr = distributions.sample(env, derive_seed(seed, r, c))
            ctx = PlanningContext(pr.workspace, robot)
            cfg = RunConfig(running_time=running_time, seed=derive_seed(seed, c),
                            clock="work")
            # Same seed and the work clock: the stopped run's path is the full run's first one.
            stop = StopHandle()
            first = ctx.plan(pr.start, pr.goal, PlannerSpec(planner), cfg, stop=stop,
                             on_first_solution=lambda cost: stop.stop("first"))
            final = ctx.plan(pr.start, pr.goal, PlannerSpec(planner), cfg)
            ax = axes[r][c]
            draw_workspace(ax, pr.workspace, robot, final.path, pr.start, pr.goal,
                           first_path=first.path, n_footprints=0)
            title = f"{env} #{c}"
            if final.profile is not None:
                title += f": {final.profile.first_cost:.0f} -> {final.profile.final_cost:.0f}"
            ax.set_title(title, fontsize=9)
            ax.legend().remove()
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def profiles_figure(data: str, out: str, workspace: int | None = None,
                    planner: str | None = None) -> str:
    """Cost and normalised quality over time of every successful run of ``planner`` (None: the
    first in the data) on one workspace of the dataset ``data`` (None: the one whose runs jump
    the most), written to ``out``."""
    try:
        ds = load_dataset(data)
    except ValueError as exc:  # DatasetError: name the option it came from
        raise ValueError(f"--data: {exc}") from exc
    ok = ds.ok & (ds.planner == (planner or ds.planner[0]))
    if not ok.any():
        raise ValueError(f"--data {data!r}: no successful runs to plot")
    wid = workspace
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
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def routes_figure(bench: dict, path: str) -> str:
    """`metareason bench routes`: per map size, first solutions found (bars, plain against
    guided) and the median final cost over the best any run reached (dots), per planner."""
    plt = _pyplot()
    maps = list(bench["maps"].items())
    fig, axes = plt.subplots(2, len(maps), figsize=(4.5 * len(maps), 6.5), squeeze=False)
    for j, (name, entry) in enumerate(maps):
        summary = entry["summary"]
        planners = list(dict.fromkeys(k.split("/")[0] for k in summary))
        guides = list(dict.fromkeys(k.split("/")[1] for k in summary))
        x = np.arange(len(planners))
        width = 0.8 / max(len(guides), 1)
        for i, g in enumerate(guides):
            found = [summary.get(f"{p}/{g}", {}).get("first_solutions", 0) for p in planners]
            axes[0, j].bar(x + i * width, found, width, label=f"guide {g}")
            ratio = [summary.get(f"{p}/{g}", {}).get("final_over_best_known_median")
                     for p in planners]
            axes[1, j].plot(x + i * width, [np.nan if r is None else r for r in ratio], "o",
                            label=f"guide {g}")
        routes = next(iter(summary.values()))["routes"] if summary else 0
        axes[0, j].set_title(f"{name} cells: first solutions of {routes}")
        axes[1, j].set_title("final cost / best known (median)")
        for ax in axes[:, j]:
            ax.set_xticks(x + width * (len(guides) - 1) / 2)
            ax.set_xticklabels(planners, rotation=30, fontsize=8)
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
