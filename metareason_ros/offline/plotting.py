"""Pictures people would rather look at than read: the map with the path, and the profile."""
from __future__ import annotations

import numpy as np

from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace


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
            from metareason_ros.core.world.collision import interpolate_se2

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
