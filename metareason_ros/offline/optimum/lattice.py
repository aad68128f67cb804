"""The reference optimum of a planning problem: a deterministic search, not a best-known cost.

A* over the planner's own C-space cube (states: yaw bin x cell; see ``_search``) with an
admissible heuristic (octile distance on the cells some yaw can occupy), every state and move
checked by the planner's compiled checker, then shortened (a greedy string pull, then seeded
rounds of random shortcuts between points anywhere along the path, partial shortcuts of x, y or
yaw alone, and single-vertex moves that slide a bend to its corner), cut where it enters the
goal region, and verified with the exact footprint check. Plain A* and a weighted one (1.05)
are both searched: they can end in opposite turning directions, and either may shorten better.
The lattice is resolution-complete: where a passage is too tight for cell-centred poses the
search finds the wide route or nothing, so the optimum is the least of the shortened lattice
path and the best cost any sampling planner found for the problem (``combine``). What each
stored optimum came from is recorded (``OptimumResult.source``).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from metareason_ros.offline.optimum import _search
from metareason_ros.core.planning.planner import PlanningContext
from metareason_ros.core.world.relaxed import relaxed_distance

METHOD = "lattice-astar-v2"  # recorded in manifests; change it when the search changes
SHORTCUT_ROUNDS = 8
SHORTCUT_TRIES = 2000
PERTURB_SIGMAS = (2.0, 0.5, 0.125)  # cells: vertex moves of each round, coarse to fine
# heuristic inflations of the lattice A*: 1.0 is the lattice optimum; 1.05 (at most 5% over it,
# far fewer expansions) often ends in another turning direction that shortens better. The
# shorter of the two shortened paths is kept.
WEIGHTS = (1.0, 1.05)


@dataclass
class OptimumResult:
    """The optimum of one problem and where it came from (costs in OMPL's SE(2) length)."""

    cost: float  # the least of lattice_cost and sampling_cost (nan when neither exists)
    source: str  # "lattice" | "sampling" | "none"
    lattice_cost: float  # shortened, verified lattice path; inf when the lattice has none
    lattice_raw: float  # the lattice path before shortening
    sampling_cost: float  # best cost of the sampling runs given to ``combine`` (inf: none)
    expansions: int
    seconds: float
    method: str = METHOD
    # octile distance from the start's cell to the goal region over the cells some yaw can
    # occupy: the relaxation the heuristic uses (a passage it avoids is closed at every yaw)
    relaxed: float = math.nan
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("path")
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()}


def lattice_optimum(ctx: PlanningContext, start, goal, tolerance: float = 1.0, *,
                    seed: int = 1, weights: tuple = WEIGHTS,
                    max_expansions: int = 40_000_000) -> OptimumResult:
    """Search the lattice of ``ctx``'s C-space cube from ``start`` to within ``tolerance`` of
    ``goal`` (OMPL's SE(2) distance, as the planner's goal region), shorten and verify; one
    search per heuristic weight in ``weights``, the shortest verified path kept."""
    t0 = time.monotonic()
    ctx.check_pose(start, "start")
    ctx.check_pose(goal, "goal")
    cs = ctx.cspace
    inv = 1.0 / cs.resolution
    passable = cs.passable().astype(np.uint8)
    h2d = relaxed_distance(passable, cs.resolution, float(goal[0]), float(goal[1]),
                                    float(tolerance), cs.origin_x, cs.origin_y)
    args = cs.kernel_args()
    sx, sy, syaw = (float(v) for v in start)
    gx, gy, gyaw = (float(v) for v in goal)
    syaw, gyaw = _wrap(syaw), _wrap(gyaw)
    relaxed = float(h2d[int((sy - cs.origin_y) * inv) * cs.occupied.shape[1]
                        + int((sx - cs.origin_x) * inv)])
    best, best_raw, best_path, expansions = math.inf, math.inf, None, 0
    for weight in weights:
        raw, states, n = _search.lattice_search(*args, h2d, sx, sy, syaw, gx, gy, gyaw,
                                                float(tolerance), float(weight),
                                                int(max_expansions))
        expansions += int(n)
        if not math.isfinite(raw):
            break  # no lattice path: another weight finds none either
        best_raw = min(best_raw, float(raw))
        poses = np.vstack([[sx, sy, syaw], _state_poses(cs, states)])
        poses = _search.string_pull(*args, _turning_points(poses))
        poses = _simplify(ctx, poses, seed)
        poses = _enter_goal_region(poses, (gx, gy, gyaw), float(tolerance))
        if not cs.path_free(poses):
            continue  # never report a path the exact check rejects
        cost = float(_search.se2_length(poses))
        if cost < best:
            best, best_path = cost, poses
    if best_path is None:
        # no lattice path, or none that verified: the sampling runs decide instead
        return OptimumResult(math.nan, "none", math.inf, best_raw, math.inf, expansions,
                             time.monotonic() - t0, relaxed=relaxed)
    return OptimumResult(best, "lattice", best, best_raw, math.inf, expansions,
                         time.monotonic() - t0, relaxed=relaxed, path=best_path)


def combine(result: OptimumResult, sampling_costs) -> OptimumResult:
    """The optimum given the lattice result and sampling planners' final costs."""
    finite = [float(c) for c in sampling_costs if c is not None and math.isfinite(c)]
    best = min(finite) if finite else math.inf
    lat = result.lattice_cost
    if not math.isfinite(lat) and not finite:
        cost, source = math.nan, "none"
    elif lat <= best:
        cost, source = lat, "lattice"
    else:
        cost, source = best, "sampling"
    return OptimumResult(cost, source, lat, result.lattice_raw, best, result.expansions,
                         result.seconds, result.method, result.relaxed, result.path)


def _state_poses(cs, states: np.ndarray) -> np.ndarray:
    n, h, w = cs.shape
    b, rem = np.divmod(states, h * w)
    r, c = np.divmod(rem, w)
    return np.stack([cs.origin_x + (c + 0.5) * cs.resolution,
                     cs.origin_y + (r + 0.5) * cs.resolution,
                     -math.pi + (b + 0.5) * (2 * math.pi / n)], axis=1)


def _turning_points(poses: np.ndarray) -> np.ndarray:
    """Drop the poses inside straight runs of one move (kept: ends and every change)."""
    if len(poses) <= 2:
        return poses
    d = np.diff(poses, axis=0)
    d[:, 2] = (d[:, 2] + math.pi) % (2 * math.pi) - math.pi
    same = np.all(np.isclose(d[1:], d[:-1], atol=1e-9), axis=1)
    keep = np.r_[True, ~same, True]
    return np.ascontiguousarray(poses[keep])


def _simplify(ctx: PlanningContext, poses: np.ndarray, seed: int) -> np.ndarray:
    """Shortcut rounds (compiled, seeded) until a round gains less than a millimetre."""
    cs = ctx.cspace
    args = cs.kernel_args()
    best = _search.se2_length(poses)
    for r in range(SHORTCUT_ROUNDS):
        poses = _search.shortcut(*args, poses, SHORTCUT_TRIES, int(seed) * 1009 + r)
        poses = _search.partial_shortcut(*args, poses, SHORTCUT_TRIES, int(seed) * 2003 + r)
        for j, sigma in enumerate(PERTURB_SIGMAS):
            poses = _search.perturb(*args, poses, SHORTCUT_TRIES, int(seed) * 3001 + 17 * r + j,
                                    sigma * cs.resolution)
        new = _search.se2_length(poses)
        if new > best - 1e-3:
            break
        best = new
    return np.ascontiguousarray(poses)


def _enter_goal_region(poses: np.ndarray, goal, tol: float) -> np.ndarray:
    """Cut the path where it first enters the goal region (as a planner's path ends there): a
    lattice path ends at a cell centre somewhere inside it."""
    def dist(p):
        return math.hypot(p[0] - goal[0], p[1] - goal[1]) + \
            _search.YAW_WEIGHT * abs(_wrap(p[2] - goal[2]))

    def at(a, b, f):
        d = _wrap(b[2] - a[2])
        return np.array([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]),
                         _wrap(a[2] + f * d)])

    for i in range(len(poses) - 1):
        a, b = poses[i], poses[i + 1]
        fs = np.linspace(0.0, 1.0, 257)
        inside = [f for f in fs if dist(at(a, b, f)) <= tol]
        if not inside:
            continue
        lo, hi = 0.0, inside[0]  # bisect the first entry (dist is continuous along a segment)
        if dist(at(a, b, lo)) <= tol:
            return np.ascontiguousarray(poses[:i + 1])
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if dist(at(a, b, mid)) <= tol else (mid, hi)
        return np.ascontiguousarray(np.vstack([poses[:i + 1], at(a, b, hi)]))
    return poses


def _wrap(a: float) -> float:
    return (float(a) + math.pi) % (2 * math.pi) - math.pi
