"""Normalisers: predict a problem's optimal path cost, the "optimal" of normalised quality q.

One interface: ``predict(workspace, start, goal) -> float`` in the profile's cost unit (OMPL's
SE(2) path length: metres + 0.5 x radians turned; the classical normalisers below return metres,
which under-estimates by the turning term; learned ones are trained on reference optima).
"""
from __future__ import annotations

import abc
import math
import os
import hashlib
import json

import numpy as np

from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.core.world.collision import CSpaceMap
from metareason_ros.core.process_pool import pool_map


class Normaliser(abc.ABC):
    name = "normaliser"

    @abc.abstractmethod
    def predict(self, workspace: Workspace, start, goal) -> float:
        """Predicted optimal path cost from start to goal (x, y, yaw) on the workspace."""

    def prepare(self, workspace: Workspace) -> None:
        """Do the per-map part of ``predict`` now (a node calls this when a map arrives, so that
        each request pays only for its start and goal). Nothing to do by default."""


class StraightLine(Normaliser):
    """The paper's coarse baseline: the straight-line distance from start to goal."""

    name = "straight_line"

    def predict(self, workspace, start, goal) -> float:
        return float(math.hypot(goal[0] - start[0], goal[1] - start[1]))


class Geodesic(Normaliser):
    """Shortest path for a disc of the robot's inscribed radius (fast marching on the grid,
    compiled, stopped at the start: ``_fmm.py``).

    Any robot configuration along the true optimal path keeps at least its inscribed radius of
    clearance, so this is close to a lower bound of the translational length. Exact up to the
    grid: fast marching has sub-cell accuracy (first order). Falls back to the straight line
    when the inflated map disconnects start and goal (narrow doors the robot turns through).
    """

    name = "geodesic"

    def __init__(self, robot: Robot | None = None, clearance: float | None = None,
                 max_cells: int = 16_384):
        robot = robot or Robot.l_shape()
        self.max_cells = int(max_cells)
        self.clearance = robot.inscribed_radius if clearance is None else float(clearance)
        self._cache: tuple | None = None  # (fingerprint, free mask, coarse free mask, factor)

    def _masks(self, ws: Workspace) -> tuple:
        """(free mask, coarse free mask, factor) of ``ws``, computed once per map: a robot stack
        plans many requests on one map, and only the march depends on start and goal."""
        from metareason_ros.core.normalise._fmm import clear_cells  # lazy: pulls numba (~0.25 s)

        key = ws.fingerprint()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1:]
        # clear: the cell centre is more than the clearance from every obstacle cell's centre,
        # less the half cell from that centre to the obstacle square's edge
        f = self.factor(ws)
        free, coarse = clear_cells(ws.occupied, self.clearance / ws.resolution + 0.5, f)
        self._cache = (key, free, coarse, f)
        return self._cache[1:]

    def prepare(self, workspace: Workspace) -> None:
        self._masks(workspace)

    def free_mask(self, ws: Workspace) -> np.ndarray:
        """Cells whose centre is more than the clearance from every obstacle and the edge."""
        return self._masks(ws)[0]

    def factor(self, ws: Workspace) -> int:
        """Coarsening of the march: at most ``max_cells`` cells (a 500 x 500 map marches on 4 x 4
        blocks). A block is free only if all its cells are, which keeps the path a block's width
        off obstacles: on the committed datasets that is closer to the planners' optima (they
        pay for turning) than 2 x 2 blocks (accuracy 95.2 vs 92.0% on forest, within 0.1 points
        or better elsewhere), and the march is 4 x smaller."""
        return max(1, math.ceil(math.sqrt(ws.occupied.size / self.max_cells)))

    def distance_field(self, ws: Workspace, goal, start=None):
        """(field, factor): geodesic distance (m) from the goal to every free block centre of
        the coarsened grid (inf elsewhere). With ``start``, the march stops once the start's
        block is final (the rest of the field is then incomplete)."""
        from metareason_ros.core.normalise._fmm import march  # lazy: pulls numba (~0.25 s)

        _, free, f = self._masks(ws)
        res = ws.resolution * f
        col, row = self._block(ws, goal, f, free.shape)
        stop = self._block(ws, start, f, free.shape) if start is not None else (-1, -1)
        field = march(free, res, row, col, stop[1], stop[0])
        gx, gy = self._centre(ws, col, row, f)
        field += math.hypot(goal[0] - gx, goal[1] - gy)  # the goal itself, not its block centre
        return field, f

    @staticmethod
    def _block(ws, pose, f, shape):
        col, row = ws.world_to_cell(pose[0], pose[1])
        return (int(np.clip(col // f, 0, shape[1] - 1)), int(np.clip(row // f, 0, shape[0] - 1)))

    @staticmethod
    def _centre(ws, col, row, f):
        return (ws.origin_x + (col + 0.5) * f * ws.resolution,
                ws.origin_y + (row + 0.5) * f * ws.resolution)

    def length(self, workspace, start, goal) -> float:
        """The disc's shortest path length; inf where the inflated map disconnects the two."""
        field, f = self.distance_field(workspace, goal, start)
        col, row = self._block(workspace, start, f, field.shape)
        d = field[row, col]
        if not np.isfinite(d):
            return math.inf
        sx, sy = self._centre(workspace, col, row, f)
        return float(d + math.hypot(start[0] - sx, start[1] - sy))

    def predict(self, workspace, start, goal) -> float:
        d = self.length(workspace, start, goal)
        return d if math.isfinite(d) else StraightLine().predict(workspace, start, goal)


class FootprintGeodesic(Normaliser):
    """Shortest route of the robot's reference point over the cells some heading of its
    footprint may occupy (``CSpaceMap.passable``, from the planner's own C-space map), by fast
    marching.

    A relaxation of the planning problem, so (to the grid's accuracy) a lower bound of the
    optimum's length: every pose of a collision-free path lies in such a cell. Unlike the
    inscribed disc it closes a gap the footprint cannot pass at any heading, which is why the
    CNN uses it as its floor (``CNNNormaliser.floor``). The C-space map costs about half a second
    per 500 x 500 map (once per map, ``prepare``); each request is one march, on blocks of at
    most ``max_cells`` cells (2 x 2 on a 500 x 500 map: 5 ms instead of 21 ms for the full grid,
    the route within 0.5% of it on the maps tried). Falls back to the straight line where no
    cell route exists.
    """

    name = "footprint_geodesic"
    # route lengths by (settings, map, start, goal), shared by every instance of a process: the
    # offline tools ask for each problem once per planner and per command (train, evaluate),
    # and the C-space map behind an answer costs half a second
    _lengths: dict = {}
    MEMO_SIZE = 50_000  # entries (about 15 MB); cleared when full

    def __init__(self, robot: Robot | None = None, max_cells: int = 65_536, n_yaw: int = 64,
                 margin: float = 0.25):
        self.robot = robot or Robot.l_shape()
        self.max_cells = int(max_cells)
        self.n_yaw, self.margin = int(n_yaw), float(margin)  # as PlanningContext builds it
        self._cache: tuple | None = None  # (fingerprint, passable mask, factor)
        self._settings = (tuple(self.robot.flat()), self.max_cells, self.n_yaw, self.margin)

    def _mask(self, ws: Workspace) -> tuple:
        key = ws.fingerprint()
        if self._cache is None or self._cache[0] != key:
            passable = CSpaceMap.build(ws, self.robot, n_yaw=self.n_yaw,
                                       margin=self.margin).passable()
            f = max(1, math.ceil(math.sqrt(passable.size / self.max_cells)))
            if f > 1:  # a block is passable if any of its cells is: still a relaxation
                h, w = passable.shape
                pad = np.zeros((-(-h // f) * f, -(-w // f) * f), dtype=bool)
                pad[:h, :w] = passable
                passable = pad.reshape(pad.shape[0] // f, f, pad.shape[1] // f, f).any(
                    axis=(1, 3))
            self._cache = (key, np.ascontiguousarray(passable), f)
        return self._cache[1:]

    def prepare(self, workspace: Workspace) -> None:
        self._mask(workspace)

    @classmethod
    def forget(cls) -> None:
        """Empty the memo of route lengths (a benchmark times marches, not lookups)."""
        cls._lengths.clear()

    def length(self, workspace, start, goal) -> float:
        """Cell-centre route length (m) from the goal's cell to the start's; inf: none."""
        from metareason_ros.core.normalise._fmm import march  # lazy: pulls numba (~0.25 s)

        key = self._key(workspace, start, goal)
        memo = FootprintGeodesic._lengths
        if key in memo:
            return memo[key]
        passable, f = self._mask(workspace)
        (sc, sr), (gc, gr) = (Geodesic._block(workspace, p, f, passable.shape)
                              for p in (start, goal))
        if not (passable[sr, sc] and passable[gr, gc]):
            d = math.inf
        else:
            d = float(march(passable, workspace.resolution * f, gr, gc, sr, sc)[sr, sc])
        if len(memo) >= self.MEMO_SIZE:
            memo.clear()
        memo[key] = d
        return d

    def predict(self, workspace, start, goal) -> float:
        d = self.length(workspace, start, goal)
        return d if math.isfinite(d) else StraightLine().predict(workspace, start, goal)

    def fill(self, problems, workers: int | None = None) -> int:
        """March the (workspace, start, goal) ``problems`` not yet in the memo or the on-disk
        route store (`RouteStore`) on a pool of ``workers`` processes (default: all cores), so
        that a dataset's thousand C-space maps are built side by side, and add them to the
        store; returns how many were marched."""
        memo = FootprintGeodesic._lengths
        store = RouteStore.for_settings(self._settings)
        if store is not None:
            store.load_into(memo)
        todo, seen = [], set()
        for ws, start, goal in problems:
            key = self._key(ws, start, goal)
            if key not in memo and key not in seen:
                seen.add(key)
                todo.append((self._settings, ws, tuple(start), tuple(goal)))
        workers = max(1, min(workers or os.cpu_count() or 1, len(todo)))
        marched = []
        if len(todo) < 4 or workers == 1:  # not worth the processes
            for _, ws, start, goal in todo:
                marched.append((self._key(ws, start, goal), self.length(ws, start, goal)))
        else:
            if len(memo) + len(todo) > self.MEMO_SIZE:
                memo.clear()

            def keep(kv):
                memo.__setitem__(*kv)
                marched.append(kv)

            pool_map(_march_one, todo, workers, keep)
        if store is not None:
            store.add(marched)
        return len(todo)

    def _key(self, workspace, start, goal) -> tuple:
        return (self._settings, workspace.fingerprint(), tuple(map(float, start[:2])),
                tuple(map(float, goal[:2])))


class RouteStore:
    """Footprint-route lengths kept on disk between commands, one JSON-lines file per route
    setting (robot, block size, C-space map's yaw bins and margin, ``VERSION``) under
    ``$METAREASON_CACHE_DIR`` (default ``~/.cache/metareason``; ``off`` keeps nothing). Each
    line is one problem keyed by its map's content fingerprint, start and goal, so a changed map
    is a new entry, never a stale one; a line that does not parse (a write cut short) is skipped.
    It spares every train and evaluate command the march of a dataset's routes (about 45 min for
    the 1,800 training workspaces on 2 cores). Only the offline tools' ``fill`` reads and writes
    it; a node's requests never touch the disk."""

    VERSION = 1  # change when the passable mask or the march changes what a route's length is
    _loaded: set = set()  # paths read into this process's memo

    def __init__(self, path: str):
        self.path = path

    @classmethod
    def for_settings(cls, settings: tuple) -> "RouteStore | None":

        root = os.environ.get("METAREASON_CACHE_DIR") or os.path.join(
            os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "metareason")
        if root == "off":
            return None
        tag = hashlib.sha1(json.dumps([cls.VERSION, list(settings[0]), *settings[1:]])
                           .encode()).hexdigest()[:16]
        return cls(os.path.join(root, "footprint_routes", f"{tag}.jsonl"))

    def load_into(self, memo: dict) -> int:
        """Read the store's routes into ``memo`` once per process; returns how many."""
        if self.path in RouteStore._loaded:
            return 0
        RouteStore._loaded.add(self.path)
        n = 0
        try:
            with open(self.path, encoding="utf-8") as f:
                lines = f.readlines()
        except OSError:
            return 0
        for line in lines:
            try:
                row = json.loads(line)
                settings = row["settings"]
                key = ((tuple(settings[0]), *settings[1:]), row["map"], tuple(row["start"]),
                       tuple(row["goal"]))
                d = math.inf if row["length"] is None else float(row["length"])
            except (ValueError, KeyError, TypeError, IndexError):
                continue
            memo[key] = d
            n += 1
        return n

    def add(self, routes) -> None:
        """Append (memo key, length) pairs in one write; a line cut short by a concurrent
        writer or a kill is skipped on reading. A store that cannot be written is left alone."""

        lines = []
        for (settings, fp, start, goal), d in routes:
            lines.append(json.dumps({"settings": [list(settings[0]), *settings[1:]], "map": fp,
                                     "start": list(start), "goal": list(goal),
                                     "length": d if math.isfinite(d) else None}) + "\n")
        if not lines:
            return
        try:
            os.makedirs(os.path.dirname(self.path), exist_ok=True)
            with open(self.path, "a", encoding="utf-8") as f:
                f.write("".join(lines))
        except OSError:
            pass


def fill_routes(normaliser, problems) -> None:
    """Before many predictions: march the footprint routes of ``problems`` (workspace, start,
    goal) on every core, for a footprint geodesic or a normaliser floored by one; else nothing."""
    floor = getattr(normaliser, "floor", None) or normaliser
    if isinstance(floor, FootprintGeodesic):
        floor.fill(problems)


def _march_one(item) -> tuple:
    """(memo key, route length) of one problem: a pool worker's unit of ``fill``."""
    (flat, max_cells, n_yaw, margin), ws, start, goal = item
    fg = FootprintGeodesic(Robot(np.asarray(flat, float).reshape(-1, 2)), max_cells, n_yaw,
                           margin)
    d = fg.length(ws, start, goal)
    return fg._key(ws, start, goal), d


class GroundTruth(Normaliser):
    """The dataset's reference optimum, looked up by workspace content (evaluation only)."""

    name = "ground_truth"

    def __init__(self, optima: dict):
        self.optima = dict(optima)  # (workspace fingerprint, start, goal) -> optimum

    @staticmethod
    def key(workspace, start, goal):
        return (workspace.fingerprint(), tuple(np.round(start, 6)), tuple(np.round(goal, 6)))

    def predict(self, workspace, start, goal) -> float:
        k = self.key(workspace, start, goal)
        if k not in self.optima:
            raise KeyError("ground_truth: this problem is not in the dataset it was built from")
        return float(self.optima[k])
