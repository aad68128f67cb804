"""Seeded workspace distributions: the same seed gives the same workspace, start and goal.

Every generated sample is a 500 x 500 m workspace (1 m cells, origin (0, 0)) with a start and a
goal for the default L-shaped robot (``Robot.l_shape()``: arms of 40 m and 28 m, 12 m thick,
circumscribed radius 34.5 m). ``sample(name, seed)`` draws one; ``DISTRIBUTIONS`` maps the names:

* ``two_passages``, ``forest``, ``maze``, ``bugtrap``, ``rooms``: the five training
  distributions. Each is built so that anytime planners find a first route and later jump to a
  different, shorter one (a narrow passage, a gap between obstacles, a narrow door, the short way
  round a trap).
* ``predictor_1``, ``predictor_2``, ``predictor_3``: the normaliser study of the paper (its
  Table I): start and goal fixed, one part of the workspace varying, three different layouts.
* ``map:PATH.yaml`` (not in ``DISTRIBUTIONS``, any path): random start/goal pairs on a user's own
  map_server map; see ``map_problem``.

Randomness: each distribution draws from ``numpy.random.default_rng([seed, K])`` with its own
constant K, and nothing else (no global state), so a seed always gives the same problem.

Validity and connectivity, one check for all (``Reachability``): the map is pooled to coarse cells
(2 m for these maps: a coarse cell is occupied if any of its cells is) and the yaw-binned C-space
map of ``collision.CSpaceMap`` is built on it with 32 yaw bins (~0.1 s). A voxel (yaw bin, coarse
cell) is FREE only if *every* pose in it is collision-free, footprint grown by the planner's
quarter-cell margin. FREE voxels are joined into components along x, y and yaw (cyclic): two
face-adjacent FREE voxels are joined by a straight motion that stays inside their union, so a
component is a set of poses that are all mutually reachable. Start and goal are drawn inside FREE
voxels of one component, or (fixed poses) checked to be; a geometry that fails is redrawn from
the same generator (deterministic). Hence every problem is collision-free under the exact check
and *certainly* solvable. The check is conservative (a route the robot can only squeeze through,
e.g. a narrow passage, may not join components), which is what we want: the guaranteed route is
the easy one, the narrow ones are what the planner may or may not find.
"""
from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass

import numpy as np

from metareason_ros.core.world.robot import Robot, point_in_polygon, same_robot
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.core.world.collision import CSpaceMap, FREE, kernels

SIZE = 500  # cells (and metres at 1 m resolution)

# The reachability check's C-space: yaw bins, and the coarse cell size in units of the robot's
# circumscribed radius (about 16 coarse cells per radius: 2 m cells for the L shape on 1 m maps).
REACH_YAW_BINS = 32
REACH_CELLS_PER_RADIUS = 16.0
REACH_MAX_VOXELS = 8_000_000  # coarser cells for huge maps (32 MB of labels at most)
_MAX_ATTEMPTS = 200  # geometry redraws before giving up (never reached in practice)


class DistributionError(ValueError):
    """A distribution name, map or request that cannot give problems; the message says why."""


@dataclass(frozen=True)
class Problem:
    """One planning problem drawn from a distribution."""

    workspace: Workspace
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    distribution: str
    seed: int


# ---------------------------------------------------------------------------- reachability
class Reachability:
    """Connected components of the certainly-free poses of a robot on a workspace.

    ``labels[b, r, c]`` (coarse cells, ``n_yaw`` bins, bin b covering yaw in
    [-pi + b * 2 pi / n, -pi + (b + 1) * 2 pi / n)) is 0 where the voxel is not certainly free,
    else its component id (> 0). See the module docstring for why this is sound.
    """

    def __init__(self, ws: Workspace, robot: Robot | None = None, *, n_yaw: int = REACH_YAW_BINS,
                 factor: int | None = None):
        import scipy.ndimage as ndi  # scipy submodules: 0.2-0.6 s, only where used

        robot = robot or Robot.l_shape()
        h, w = ws.occupied.shape
        if factor is None:
            target = robot.circumscribed_radius / REACH_CELLS_PER_RADIUS
            factor = max(1, int(round(target / ws.resolution)))
            while math.ceil(h / factor) * math.ceil(w / factor) * n_yaw > REACH_MAX_VOXELS:
                factor += 1
        f = int(factor)
        H, W = -(-h // f), -(-w // f)
        if (H * f, W * f) != (h, w):  # pad with occupied cells: outside the map is occupied
            pad = np.ones((H * f, W * f), dtype=bool)
            pad[:h, :w] = ws.occupied
        else:
            pad = ws.occupied
        coarse = pad.reshape(H, f, W, f).any(axis=(1, 3))
        self.factor = f
        self.cell = ws.resolution * f
        self.origin_x, self.origin_y = ws.origin_x, ws.origin_y
        self.n_yaw = int(n_yaw)
        self.shape = (H, W)
        cube = CSpaceMap.build(Workspace(coarse, self.cell, ws.origin_x, ws.origin_y), robot,
                               n_yaw=self.n_yaw).cube
        structure = ndi.generate_binary_structure(3, 1)  # face neighbours only
        labels, n = ndi.label(cube == FREE, structure=structure)
        if n:
            labels = _merge_yaw_wrap(labels, n)
        self.labels = labels.astype(np.int32, copy=False)
        self.n_components = int(self.labels.max()) if n else 0
        self._fine = ws
        self._footprint = np.ascontiguousarray(robot.footprint, dtype=float)

    def exact_free(self, pose, margin: float = 0.25) -> bool:
        """The compiled exact check on the full-resolution map (footprint grown by ``margin``
        cells, the planner's margin): a safety net under the FREE-voxel guarantee."""
        ws = self._fine
        return bool(kernels()["exact_free"](np.ascontiguousarray(ws.occupied, dtype=np.uint8),
                                             self._footprint, ws.origin_x, ws.origin_y,
                                             1.0 / ws.resolution, margin, *map(float, pose)))

    def voxel(self, pose):
        """(bin, row, col) of a pose, or None when it lies off the coarse grid."""
        x, y, yaw = (float(v) for v in pose)
        c = math.floor((x - self.origin_x) / self.cell)
        r = math.floor((y - self.origin_y) / self.cell)
        if not (0 <= r < self.shape[0] and 0 <= c < self.shape[1]):
            return None
        b = int(math.floor((yaw + math.pi) * self.n_yaw / (2 * math.pi))) % self.n_yaw
        return b, r, c

    def label_of(self, pose) -> int:
        """Component of a pose's voxel; 0 when the pose is not certainly free."""
        v = self.voxel(pose)
        return 0 if v is None else int(self.labels[v])

    def pose_in_voxel(self, rng, b: int, r: int, c: int) -> tuple[float, float, float]:
        """A random pose well inside voxel (b, r, c) (5% away from its faces)."""
        u, v, t = rng.uniform(0.05, 0.95, size=3)
        x = self.origin_x + (c + u) * self.cell
        y = self.origin_y + (r + v) * self.cell
        yaw = -math.pi + (b + t) * 2 * math.pi / self.n_yaw
        return float(x), float(y), float(yaw)

    def region_mask(self, region: np.ndarray) -> np.ndarray:
        """A fine-cell bool mask -> coarse cells lying wholly inside it."""
        f = self.factor
        H, W = self.shape
        pad = np.zeros((H * f, W * f), dtype=bool)
        pad[:region.shape[0], :region.shape[1]] = region
        return pad.reshape(H, f, W, f).all(axis=(1, 3))


def _merge_yaw_wrap(labels: np.ndarray, n: int) -> np.ndarray:
    """Join components that meet across the yaw seam (bin n_yaw - 1 next to bin 0)."""
    parent = np.arange(n + 1)

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    a, b = labels[0].ravel(), labels[-1].ravel()
    both = (a > 0) & (b > 0)
    for p, q in set(zip(a[both].tolist(), b[both].tolist())):
        rp, rq = find(p), find(q)
        if rp != rq:
            parent[max(rp, rq)] = min(rp, rq)
    roots = np.array([find(i) for i in range(n + 1)])
    _, compact = np.unique(roots, return_inverse=True)  # root 0 stays 0, others 1..m
    return compact.astype(np.int32)[labels]


def _sample_pair(reach: Reachability, rng, start_region: np.ndarray, goal_region: np.ndarray,
                 min_separation: float = 0.0):
    """Start in start_region and goal in goal_region, FREE and in one component; or None."""
    lab = reach.labels
    s_cells = reach.region_mask(start_region)
    g_cells = reach.region_mask(goal_region)
    s_labels = np.where(s_cells[None], lab, 0)
    g_labels = np.where(g_cells[None], lab, 0)
    common = np.intersect1d(np.unique(s_labels[s_labels > 0]), np.unique(g_labels[g_labels > 0]))
    if common.size == 0:
        return None
    sb, sr, sc = np.nonzero(np.isin(s_labels, common))
    for _ in range(20):
        i = int(rng.integers(len(sb)))
        label = lab[sb[i], sr[i], sc[i]]
        gb, gr, gc = np.nonzero(g_labels == label)
        if min_separation > 0:
            far = np.hypot(gr - sr[i], gc - sc[i]) * reach.cell >= min_separation + 2 * reach.cell
            gb, gr, gc = gb[far], gr[far], gc[far]
        if len(gb):
            j = int(rng.integers(len(gb)))
            start = reach.pose_in_voxel(rng, sb[i], sr[i], sc[i])
            goal = reach.pose_in_voxel(rng, gb[j], gr[j], gc[j])
            if reach.exact_free(start) and reach.exact_free(goal):
                return start, goal
    return None


def _check_fixed(reach: Reachability, start, goal) -> bool:
    a = reach.label_of(start)
    return (a > 0 and a == reach.label_of(goal) and reach.exact_free(start)
            and reach.exact_free(goal))


# ---------------------------------------------------------------------------- drawing helpers
def _rect(occ, x0, y0, x1, y1, value=True) -> None:
    """Cells with centres in [x0, x1) x [y0, y1) (metres = cells here)."""
    h, w = occ.shape
    c0, c1 = max(0, int(round(x0))), min(w, int(round(x1)))
    r0, r1 = max(0, int(round(y0))), min(h, int(round(y1)))
    if c0 < c1 and r0 < r1:
        occ[r0:r1, c0:c1] = value


def _disc(occ, cx, cy, r) -> None:
    h, w = occ.shape
    c0, c1 = max(0, int(cx - r) - 1), min(w, int(cx + r) + 2)
    r0, r1 = max(0, int(cy - r) - 1), min(h, int(cy + r) + 2)
    if c0 >= c1 or r0 >= r1:
        return
    yy, xx = np.ogrid[r0:r1, c0:c1]
    occ[r0:r1, c0:c1] |= (xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2 <= r * r


def _convex_hull(pts: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain, counter-clockwise, for a handful of points."""
    pts = sorted(map(tuple, pts))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.asarray(lower[:-1] + upper[:-1], dtype=float)


def _polygon(occ, poly: np.ndarray) -> None:
    h, w = occ.shape
    c0, c1 = max(0, int(poly[:, 0].min())), min(w, int(poly[:, 0].max()) + 1)
    r0, r1 = max(0, int(poly[:, 1].min())), min(h, int(poly[:, 1].max()) + 1)
    if c0 >= c1 or r0 >= r1:
        return
    cc, rr = np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)
    inside = point_in_polygon(np.column_stack((cc.ravel(), rr.ravel())), poly)
    occ[r0:r1, c0:c1] |= inside.reshape(cc.shape)


def _random_convex(rng, cx, cy, size) -> np.ndarray:
    n = int(rng.integers(5, 9))
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = size * rng.uniform(0.55, 1.0, n)
    pts = np.column_stack((cx + rad * np.cos(ang), cy + rad * np.sin(ang)))
    return _convex_hull(pts)


def _square_region(cx, cy, half) -> np.ndarray:
    m = np.zeros((SIZE, SIZE), dtype=bool)
    _rect(m, cx - half, cy - half, cx + half, cy + half)
    return m


def _dihedral(rng, *grids):
    """One of the 8 symmetries of the square, the same for every grid (row 0 = y = 0)."""
    k = int(rng.integers(8))
    out = []
    for g in grids:
        for _ in range(k % 4):  # +90 degrees about the centre: (x, y) -> (N - y, x)
            g = g.T[:, ::-1]
        if k >= 4:  # mirror x -> N - x
            g = g[:, ::-1]
        out.append(np.ascontiguousarray(g))
    return out


def _draw(name: str, seed: int, constant: int, build) -> Problem:
    """Redraw ``build(rng)`` -> (occ, start_region, goal_region, min_sep) until a valid pair."""
    rng = np.random.default_rng([seed, constant])
    for _ in range(_MAX_ATTEMPTS):
        occ, s_region, g_region, min_sep = build(rng)
        ws = Workspace(occ, 1.0)
        pair = _sample_pair(Reachability(ws), rng, s_region, g_region, min_sep)
        if pair is not None:
            return Problem(ws, pair[0], pair[1], name, seed)
    raise RuntimeError(f"{name} seed {seed}: no valid problem in {_MAX_ATTEMPTS} draws")


def _draw_fixed(name: str, seed: int, constant: int, build, start, goal) -> Problem:
    """Redraw the varying part ``build(rng)`` -> occ until the fixed start/goal are connected."""
    rng = np.random.default_rng([seed, constant])
    for _ in range(_MAX_ATTEMPTS):
        ws = Workspace(build(rng), 1.0)
        if _check_fixed(Reachability(ws), start, goal):
            return Problem(ws, tuple(start), tuple(goal), name, seed)
    raise RuntimeError(f"{name} seed {seed}: no valid problem in {_MAX_ATTEMPTS} draws")


# ---------------------------------------------------------------------------- distributions
def two_passages(seed: int) -> Problem:
    """The paper's motivating example: a wall with a narrow passage in the middle and a wide detour.

    A vertical wall (x = 220-280 m, 12-24 m thick) splits the map; a narrow gap 31-37 m wide lies
    at y = 200-300 m (the robot's cross-section is 28 m, so it passes only nearly aligned with
    the gap: measured, the planners find a route through it alone in 0.01 s to over 5 s), and a
    wide opening 60-89 m wide at the top or the bottom end. Start left of the wall and goal right
    of it, both at y = 180-320 m, random yaw. The short route through the gap is hard to find;
    the long detour is easy. (The first version's gap of 17-22 m was never found in 8 s.)
    """
    rng = np.random.default_rng([seed, 1])
    for _ in range(_MAX_ATTEMPTS):
        occ = np.zeros((SIZE, SIZE), dtype=bool)
        wall_x = int(rng.integers(220, 281))
        thickness = int(rng.integers(12, 25))
        occ[:, wall_x:wall_x + thickness] = True
        gap_w = int(rng.integers(31, 38))
        gap_y = int(rng.integers(200, 301 - gap_w))
        occ[gap_y:gap_y + gap_w, wall_x:wall_x + thickness] = False
        detour_w = int(rng.integers(60, 90))
        if rng.random() < 0.5:
            occ[:detour_w, wall_x:wall_x + thickness] = False
        else:
            occ[SIZE - detour_w:, wall_x:wall_x + thickness] = False
        ws = Workspace(occ, 1.0)
        sy = float(rng.uniform(180, 320))
        gy = float(rng.uniform(180, 320))
        start = (float(rng.uniform(40, wall_x - 60)), sy, float(rng.uniform(-np.pi, np.pi)))
        goal = (float(rng.uniform(wall_x + thickness + 60, SIZE - 40)), gy,
                float(rng.uniform(-np.pi, np.pi)))
        if _check_fixed(Reachability(ws), start, goal):
            return Problem(ws, start, goal, "two_passages", seed)
    raise RuntimeError(f"two_passages seed {seed}: no valid problem in {_MAX_ATTEMPTS} draws")


def forest(seed: int) -> Problem:
    """Scattered convex obstacles between a start on one side and a goal on the other.

    24-36 obstacles, each a disc (radius 10-28 m) or a random convex polygon (5-8 vertices,
    circumradius 14-38 m); half of them are centred near the start-goal line (normal spread
    55 m across it) so the straight route is blocked and the gaps between them are the routes.
    Start at x = 45-75 m, goal at x = 425-455 m (y = 60-440 m each), no obstacle within 40 m of
    either; the picture is then turned by a random one of the 8 symmetries of the square.
    """
    def build(rng):
        occ = np.zeros((SIZE, SIZE), dtype=bool)
        s = np.array([rng.uniform(45, 75), rng.uniform(60, 440)])
        g = np.array([rng.uniform(425, 455), rng.uniform(60, 440)])
        keep = 40.0
        n = int(rng.integers(24, 37))
        placed = 0
        while placed < n:
            if rng.random() < 0.5:
                t = rng.uniform(0.15, 0.85)
                c = s + t * (g - s) + rng.normal(0.0, 55.0, 2)
            else:
                c = rng.uniform(30, 470, 2)
            disc = rng.random() < 0.4
            size = rng.uniform(10, 28) if disc else rng.uniform(14, 38)
            if min(np.hypot(*(c - s)), np.hypot(*(c - g))) < size + keep:
                continue
            if disc:
                _disc(occ, c[0], c[1], size)
            else:
                _polygon(occ, _random_convex(rng, c[0], c[1], size))
            placed += 1
        occ, sr, gr = _dihedral(rng, occ, _square_region(*s, 5), _square_region(*g, 5))
        return occ, sr, gr, 0.0

    return _draw("forest", seed, 2, build)


def maze(seed: int) -> Problem:
    """A coarse maze with loops: k x k cells (k = 6 or 7, 83 or 71 m), walls 8-14 m thick.

    A random spanning tree of the cells (depth-first) is opened wall-free, which guarantees a
    route of corridors 57-75 m wide (the robot turns at junctions, not everywhere). Then 15-30%
    of the remaining inner walls get an opening too, making loops: 40% of them fully open, 60% a
    narrow door 31-40 m wide (3-12 m wider than the robot's 28 m cross-section: shortcuts that
    are found late or not at all). Posts stay at every inner corner. Start in a cell of the first column, goal in
    a cell of the last; a random symmetry of the square then turns the picture.
    """
    def build(rng):
        k = int(rng.choice([6, 7]))
        s = SIZE / k
        t = rng.uniform(8, 14)
        # walls[(cell, neighbour)]: "wall" | "open" | "door"
        walls = {}
        for i in range(k):
            for j in range(k):
                if i + 1 < k:
                    walls[((i, j), (i + 1, j))] = "wall"
                if j + 1 < k:
                    walls[((i, j), (i, j + 1))] = "wall"
        seen = {(0, 0)}
        stack = [(0, 0)]
        while stack:  # randomised depth-first search: a spanning tree
            i, j = stack[-1]
            nbrs = [(i + di, j + dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
                    if 0 <= i + di < k and 0 <= j + dj < k and (i + di, j + dj) not in seen]
            if not nbrs:
                stack.pop()
                continue
            nxt = nbrs[int(rng.integers(len(nbrs)))]
            walls[tuple(sorted(((i, j), nxt)))] = "open"
            seen.add(nxt)
            stack.append(nxt)
        p_loop = rng.uniform(0.15, 0.3)
        for key in sorted(walls):
            if walls[key] == "wall" and rng.random() < p_loop:
                walls[key] = "open" if rng.random() < 0.4 else "door"
        occ = np.zeros((SIZE, SIZE), dtype=bool)
        for ((i, j), (i2, j2)), kind in walls.items():
            if kind == "open":
                continue
            if i2 == i + 1:  # vertical wall at x = (i + 1) s, spanning row j
                x = (i + 1) * s
                y0, y1 = j * s, (j + 1) * s
                _rect(occ, x - t / 2, y0, x + t / 2, y1)
                if kind == "door":
                    d = rng.uniform(31, 40)
                    c = rng.uniform(y0 + t / 2 + d / 2, y1 - t / 2 - d / 2)
                    _rect(occ, x - t / 2, c - d / 2, x + t / 2, c + d / 2, False)
            else:  # horizontal wall at y = (j + 1) s, spanning column i
                y = (j + 1) * s
                x0, x1 = i * s, (i + 1) * s
                _rect(occ, x0, y - t / 2, x1, y + t / 2)
                if kind == "door":
                    d = rng.uniform(31, 40)
                    c = rng.uniform(x0 + t / 2 + d / 2, x1 - t / 2 - d / 2)
                    _rect(occ, c - d / 2, y - t / 2, c + d / 2, y + t / 2, False)
        for i in range(1, k):  # posts at every inner corner
            for j in range(1, k):
                _rect(occ, i * s - t / 2, j * s - t / 2, i * s + t / 2, j * s + t / 2)
        js, jg = int(rng.integers(k)), int(rng.integers(k))
        sr = np.zeros_like(occ)
        gr = np.zeros_like(occ)
        _rect(sr, 0, js * s + t / 2, s - t / 2, (js + 1) * s - t / 2)
        _rect(gr, SIZE - s + t / 2, jg * s + t / 2, SIZE, (jg + 1) * s - t / 2)
        occ, sr, gr = _dihedral(rng, occ, sr, gr)
        return occ, sr, gr, 0.0

    return _draw("maze", seed, 3, build)


def bugtrap(seed: int) -> Problem:
    """A U/C-shaped trap around the start (or, half the time, the goal), open away from the other.

    The trap: interior 90-150 m deep and 110-190 m wide, walls 10-20 m thick; its mouth (the side
    facing away from the goal) is open over 55-100 m, either the whole side (U) or between two
    lips (C). Half the time the back wall has a narrow slit, 31-37 m wide (the robot's
    cross-section is 28 m): the direct way out, hard to find. The back wall's inner face is at
    x = 200-260 m, the trap's centre at y = 150-350 m, so the two ways round it differ in length;
    0-3 extra obstacles (discs, 15-35 m) lie between it and the far pose at x = 380-455 m. The
    trapped pose lies in the back half of the trap. A random symmetry then turns the picture.
    """
    def build(rng):
        occ = np.zeros((SIZE, SIZE), dtype=bool)
        depth = rng.uniform(90, 150)
        height = rng.uniform(110, 190)
        t = rng.uniform(10, 20)
        cy = rng.uniform(150, 350)
        x_back = rng.uniform(200, 260)  # inner face of the back wall (towards the goal)
        x_mouth = x_back - depth
        y0, y1 = cy - height / 2, cy + height / 2  # interior
        _rect(occ, x_back, y0 - t, x_back + t, y1 + t)  # back wall
        if rng.random() < 0.5:  # a narrow slit through the back wall
            w = rng.uniform(31, 37)
            c = rng.uniform(y0 + w / 2 + 5, y1 - w / 2 - 5)
            _rect(occ, x_back, c - w / 2, x_back + t, c + w / 2, False)
        _rect(occ, x_mouth, y0 - t, x_back, y0)  # bottom side
        _rect(occ, x_mouth, y1, x_back, y1 + t)  # top side
        mouth = rng.uniform(55, 100)
        if mouth < height and rng.random() < 0.6:  # C: lips leave an opening of `mouth`
            m = rng.uniform(y0 + (height - mouth) * 0.2, y1 - mouth - (height - mouth) * 0.2)
            _rect(occ, x_mouth - t, y0 - t, x_mouth, m)
            _rect(occ, x_mouth - t, m + mouth, x_mouth, y1 + t)
        g = np.array([rng.uniform(380, 455), rng.uniform(60, 440)])
        for _ in range(int(rng.integers(0, 4))):
            c = np.array([rng.uniform(x_back + t + 50, 400), rng.uniform(40, 460)])
            r = rng.uniform(15, 35)
            if np.hypot(*(c - g)) > r + 40:
                _disc(occ, c[0], c[1], r)
        inner = np.zeros_like(occ)
        _rect(inner, x_back - depth / 2, y0, x_back, y1)
        far = _square_region(g[0], g[1], 5)
        trap_start = rng.random() < 0.5
        sr, gr = (inner, far) if trap_start else (far, inner)
        occ, sr, gr = _dihedral(rng, occ, sr, gr)
        return occ, sr, gr, 0.0

    return _draw("bugtrap", seed, 4, build)


def rooms(seed: int) -> Problem:
    """Rooms joined by doors: a 3-4 x 3-4 grid of rooms with jittered walls (8-14 m thick).

    A random spanning tree of the rooms gets wide doors (48-70 m), every other inner wall a door
    with probability 0.6, 31-45 m wide (they only just pass the robot's 28 m cross-section:
    shortcuts that are found late or not at all). Door positions along the walls vary. Start in one corner room, goal in the
    opposite one; a random symmetry of the square turns the picture.
    """
    def build(rng):
        nx, ny = int(rng.integers(3, 5)), int(rng.integers(3, 5))
        t = rng.uniform(8, 14)
        xs = np.concatenate(([0.0], np.arange(1, nx) * SIZE / nx + rng.uniform(-15, 15, nx - 1),
                             [SIZE]))
        ys = np.concatenate(([0.0], np.arange(1, ny) * SIZE / ny + rng.uniform(-15, 15, ny - 1),
                             [SIZE]))
        occ = np.zeros((SIZE, SIZE), dtype=bool)
        for x in xs[1:-1]:
            _rect(occ, x - t / 2, 0, x + t / 2, SIZE)
        for y in ys[1:-1]:
            _rect(occ, 0, y - t / 2, SIZE, y + t / 2)
        edges = []
        for i in range(nx):
            for j in range(ny):
                if i + 1 < nx:
                    edges.append(((i, j), (i + 1, j)))
                if j + 1 < ny:
                    edges.append(((i, j), (i, j + 1)))
        order = rng.permutation(len(edges))
        parent = {(i, j): (i, j) for i in range(nx) for j in range(ny)}

        def find(a):
            while parent[a] != a:
                a = parent[a]
            return a

        for e in order:  # random spanning tree (Kruskal on a shuffled edge list)
            a, b = edges[e]
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[ra] = rb
                width = rng.uniform(48, 70)
            elif rng.random() < 0.6:
                width = rng.uniform(31, 45)
            else:
                continue
            (i, j), (i2, _) = a, b
            if i2 == i + 1:  # door in the vertical wall at xs[i + 1], between ys[j], ys[j + 1]
                lo, hi = ys[j] + t / 2 + 3, ys[j + 1] - t / 2 - 3
                c = rng.uniform(lo + width / 2, max(lo + width / 2, hi - width / 2))
                x = xs[i + 1]
                _rect(occ, x - t / 2, c - width / 2, x + t / 2, c + width / 2, False)
            else:
                lo, hi = xs[i] + t / 2 + 3, xs[i + 1] - t / 2 - 3
                c = rng.uniform(lo + width / 2, max(lo + width / 2, hi - width / 2))
                y = ys[j + 1]
                _rect(occ, c - width / 2, y - t / 2, c + width / 2, y + t / 2, False)
        sr = np.zeros_like(occ)
        gr = np.zeros_like(occ)
        _rect(sr, 0, 0, xs[1] - t / 2, ys[1] - t / 2)
        _rect(gr, xs[-2] + t / 2, ys[-2] + t / 2, SIZE, SIZE)
        occ, sr, gr = _dihedral(rng, occ, sr, gr)
        return occ, sr, gr, 0.0

    return _draw("rooms", seed, 5, build)


# ---------------------------------------------------------------------------- normaliser study
# Fixed poses as in the paper's Table II: straight-line distances 440 m (I) and 622.25 m (II, III).
PREDICTOR_POSES = {
    "predictor_1": ((30.0, 250.0, 0.0), (470.0, 250.0, math.pi)),
    "predictor_2": ((30.0, 30.0, 0.0), (470.0, 470.0, math.pi)),
    "predictor_3": ((30.0, 30.0, 0.0), (470.0, 470.0, math.pi)),
}


def predictor_1(seed: int) -> Problem:
    """Normaliser study I, "gates": start (30, 250), goal (470, 250), 440 m apart.

    Fixed: two full-height walls, 14 m thick, at x = 163-177 and 323-337 m. Varying: each has one
    opening 60-110 m wide centred at y = 100-400 m, so the path runs straight (440 m) when both
    line up with the poses and zigzags (up to about 650 m) when they do not.
    """
    def build(rng):
        occ = np.zeros((SIZE, SIZE), dtype=bool)
        for x in (170.0, 330.0):
            _rect(occ, x - 7, 0, x + 7, SIZE)
            w = rng.uniform(60, 110)
            c = rng.uniform(100, 400)
            _rect(occ, x - 7, c - w / 2, x + 7, c + w / 2, False)
        return occ

    return _draw_fixed("predictor_1", seed, 11, build, *PREDICTOR_POSES["predictor_1"])


def predictor_2(seed: int) -> Problem:
    """Normaliser study II, "block and flanks": start (30, 30), goal (470, 470), 622 m apart.

    Fixed: a 150 x 150 m block in the middle ([175, 325]^2) across the diagonal. Varying: 1-3
    rectangles (40-130 m a side) in each of the two flanking quadrants (x < 250 < y and
    y < 250 < x), which narrow or close the two ways round the block.
    """
    def build(rng):
        occ = np.zeros((SIZE, SIZE), dtype=bool)
        _rect(occ, 175, 175, 325, 325)
        for flip in (False, True):
            for _ in range(int(rng.integers(1, 4))):
                w, h = rng.uniform(40, 130, 2)
                x = rng.uniform(0, 250 - w)
                y = rng.uniform(250, 500 - h)
                if flip:
                    x, y, w, h = y, x, h, w
                _rect(occ, x, y, x + w, y + h)
        return occ

    return _draw_fixed("predictor_2", seed, 12, build, *PREDICTOR_POSES["predictor_2"])


def predictor_3(seed: int) -> Problem:
    """Normaliser study III, "discs on the diagonal": start (30, 30), goal (470, 470).

    Fixed: two 110 x 110 m blocks in the empty corners (top-left, bottom-right). Varying: 3-9
    discs (radius 18-50 m) centred in [120, 380]^2, around the diagonal: sometimes the straight
    line (622 m) is free, sometimes the path weaves between or around them.
    """
    def build(rng):
        occ = np.zeros((SIZE, SIZE), dtype=bool)
        _rect(occ, 0, 390, 110, 500)
        _rect(occ, 390, 0, 500, 110)
        for _ in range(int(rng.integers(3, 10))):
            c = rng.uniform(120, 380, 2)
            _disc(occ, c[0], c[1], rng.uniform(18, 50))
        return occ

    return _draw_fixed("predictor_3", seed, 13, build, *PREDICTOR_POSES["predictor_3"])


# ---------------------------------------------------------------------------- user maps
MAP_PREFIX = "map:"
MAP_CONSTANT = 100
_MAP_CACHE: dict = {}
_MAP_CACHE_SIZE = 4
_MAP_LOCK = threading.Lock()


def default_min_separation(ws: Workspace, robot: Robot) -> float:
    """Start and goal at least max(robot diameter, 25% of the map's diagonal) apart (metres)."""
    fp = robot.footprint
    diameter = float(np.max(np.hypot(fp[:, None, 0] - fp[None, :, 0],
                                     fp[:, None, 1] - fp[None, :, 1])))
    w, h = ws.size_m
    return max(diameter, 0.25 * math.hypot(w, h))


class _MapSampler:
    """A loaded map with its reachability structure; what ``map_problem`` caches per file."""

    def __init__(self, path: str, robot: Robot, min_separation: float | None):
        import scipy.ndimage as ndi  # scipy submodules: 0.2-0.6 s, only where used

        self.path = path
        self.workspace = Workspace.from_yaml(path)
        self.robot = robot
        self.min_separation = (default_min_separation(self.workspace, robot)
                               if min_separation is None else float(min_separation))
        reach = self.reach = Reachability(self.workspace, robot)
        self.constant = int(self.workspace.fingerprint()[:8], 16)  # same map, same problems
        H, W = reach.shape
        self.need = self.min_separation + 2 * reach.cell  # voxel centres +- half a cell each
        flat = reach.labels.ravel()
        nz = np.flatnonzero(flat)
        lab = flat[nz]
        order = np.argsort(lab, kind="stable")
        nz, lab = nz[order], lab[order]
        bounds = np.searchsorted(lab, np.arange(1, reach.n_components + 2))
        self.voxels = {}  # label -> (flat voxel indices, rows, cols)
        self.partnered = {}  # label -> bool per voxel: a far-enough voxel of the label exists
        boxes = ndi.find_objects(reach.labels) if reach.n_components else []
        for label, box in enumerate(boxes, start=1):
            if box is None:
                continue
            extent = math.hypot(box[1].stop - box[1].start, box[2].stop - box[2].start)
            if extent * reach.cell < self.need:  # cheap reject: the bounding box is too small
                continue
            idx = nz[bounds[label - 1]:bounds[label]]
            rc = idx % (H * W)
            cells = np.unique(rc)
            pts = np.column_stack((cells // W, cells % W)).astype(float)
            hull = _hull_points(pts)  # the farthest point from any point is a hull vertex
            far = np.zeros(len(cells), dtype=bool)
            for k in range(0, len(hull), 64):
                d2 = ((pts[:, None, :] - hull[None, k:k + 64, :]) ** 2).sum(-1).max(axis=1)
                far |= np.sqrt(d2) * reach.cell >= self.need
            if not far.any():
                continue
            self.voxels[label] = (idx, rc // W, rc % W)
            self.partnered[label] = np.isin(rc, cells[far])
        if not self.voxels:
            raise DistributionError(
                f"map {path!r}: no two collision-free poses at least {self.min_separation:.1f} m "
                f"apart in one connected free region for the robot (circumscribed radius "
                f"{robot.circumscribed_radius:.1f} m, checked conservatively on "
                f"{reach.cell:g} m cells); the map is too small or too cluttered for it, or pass "
                "a smaller min_separation to map_problem()")
        self.labels = np.asarray(sorted(self.voxels))
        self.weights = np.array([self.partnered[lb].sum() for lb in self.labels], dtype=float)

    def sample(self, seed: int, name: str) -> Problem:
        reach = self.reach
        H, W = reach.shape
        rng = np.random.default_rng([seed, MAP_CONSTANT, self.constant])
        for _ in range(_MAX_ATTEMPTS):
            pick = rng.choice(len(self.labels), p=self.weights / self.weights.sum())
            idx, rows, cols = self.voxels[int(self.labels[pick])]
            cand = np.flatnonzero(self.partnered[int(self.labels[pick])])
            i = int(cand[rng.integers(len(cand))])
            far = np.flatnonzero(np.hypot(rows - rows[i], cols - cols[i]) * reach.cell
                                 >= self.need)
            j = int(far[rng.integers(len(far))])
            poses = []
            for v in (idx[i], idx[j]):
                b, rc = divmod(int(v), H * W)
                poses.append(reach.pose_in_voxel(rng, b, rc // W, rc % W))
            if reach.exact_free(poses[0]) and reach.exact_free(poses[1]):
                return Problem(self.workspace, poses[0], poses[1], name, seed)
        raise RuntimeError(f"{name} seed {seed}: no valid pair in {_MAX_ATTEMPTS} draws")


def _hull_points(pts: np.ndarray) -> np.ndarray:
    """Convex hull vertices of many grid points (the farthest point from any point is one)."""
    if len(pts) <= 3:
        return pts
    try:
        # scipy.spatial: ~0.2 s, only for this distribution
        from scipy.spatial import ConvexHull, QhullError

        try:
            return pts[ConvexHull(pts).vertices]
        except QhullError:  # collinear points
            pass
    except ImportError:  # pragma: no cover
        pass
    lo, hi = np.lexsort((pts[:, 1], pts[:, 0]))[[0, -1]]
    return pts[[lo, hi]]


def map_problem(path: str, seed: int, *, robot: Robot | None = None,
                min_separation: float | None = None) -> Problem:
    """A random collision-free, connected start/goal pair on a map_server map.

    Any size, resolution and origin (``Workspace.from_yaml``; unknown cells count as occupied).
    Start and goal lie in certainly-free voxels of one connected component of the conservative
    C-space check (module docstring), so both poses are collision-free for the robot and a path
    between them exists; their positions are at least ``min_separation`` metres apart (default:
    ``default_min_separation``, max(robot diameter, 25% of the map diagonal)). The map and its
    components are loaded once per (file, robot, separation) in a process and cached (the
    file's modification time is part of the key).

    Raises DistributionError (a ValueError) when the file does not exist or is not a valid map,
    and when no two such poses exist.
    """
    robot = robot or Robot.l_shape()
    if not isinstance(path, str) or not path:
        raise DistributionError(f"distribution '{MAP_PREFIX}PATH': give the path of a "
                                "map_server .yaml file after 'map:'")
    full = os.path.abspath(os.path.expanduser(path))
    if not os.path.isfile(full):
        raise DistributionError(f"distribution '{MAP_PREFIX}{path}': map file {path!r} does not "
                                f"exist (looked for {full})")
    st = os.stat(full)
    key = (full, st.st_mtime_ns, st.st_size, robot.footprint.tobytes(),
           None if min_separation is None else float(min_separation))
    with _MAP_LOCK:
        sampler = _MAP_CACHE.get(key)
        if sampler is None:
            try:
                sampler = _MapSampler(full, robot, min_separation)
            except DistributionError:
                raise
            except ValueError as exc:  # WorkspaceError: a broken YAML or image
                raise DistributionError(f"distribution '{MAP_PREFIX}{path}': {exc}") from exc
            if len(_MAP_CACHE) >= _MAP_CACHE_SIZE:
                _MAP_CACHE.pop(next(iter(_MAP_CACHE)))
            _MAP_CACHE[key] = sampler
    return sampler.sample(int(seed), f"{MAP_PREFIX}{path}")


# ---------------------------------------------------------------------------- registry
DISTRIBUTIONS = {
    "two_passages": two_passages,
    "forest": forest,
    "maze": maze,
    "bugtrap": bugtrap,
    "rooms": rooms,
    "predictor_1": predictor_1,
    "predictor_2": predictor_2,
    "predictor_3": predictor_3,
}
TRAINING_DISTRIBUTIONS = ("two_passages", "forest", "maze", "bugtrap", "rooms")
PREDICTOR_DISTRIBUTIONS = ("predictor_1", "predictor_2", "predictor_3")


def names() -> list[str]:
    """Every valid name: the registered distributions and the ``map:PATH.yaml`` form."""
    return sorted(DISTRIBUTIONS) + [f"{MAP_PREFIX}PATH.yaml"]


def sample(name: str, seed: int, robot: Robot | None = None) -> Problem:
    """Draw problem ``seed`` of distribution ``name`` (a key of DISTRIBUTIONS or map:PATH.yaml).

    ``robot``: whose start and goal poses are drawn on a ``map:`` (default the L shape); the
    built-in distributions are drawn for the L shape only (their passages are sized for it)."""
    if isinstance(name, str) and name.startswith(MAP_PREFIX):
        return map_problem(name[len(MAP_PREFIX):], int(seed), robot=robot)
    if name not in DISTRIBUTIONS:
        raise DistributionError(f"distribution: unknown name {name!r}; choose one of "
                                f"{', '.join(names())}")
    if robot is not None and not same_robot(robot, Robot.l_shape()):
        raise DistributionError(f"distribution {name!r} is drawn for the L-shaped robot only; "
                                "use map:PATH.yaml for another footprint")
    return DISTRIBUTIONS[name](int(seed))
