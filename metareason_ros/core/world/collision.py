"""Collision checking for a polygon robot on an occupancy grid.

Two checkers with one meaning of "in collision": the robot's closed footprint touches an
occupied cell's closed square, or leaves the map (everything outside the grid is occupied).

* ``exact_collides`` is the reference: exact polygon-versus-square geometry, used to verify
  returned paths and to test the fast checker.
* ``CSpaceMap`` is what the planner uses: a precomputed yaw-binned configuration-space map
  (one lookup per state) plus a compiled motion check. It is conservative by construction:
  each yaw bin's obstacle mask is the union over the whole bin (sub-angle samples inflated by
  the rotation chord) and over every position of the reference point within its cell.
"""
from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass
import json
import os

import numpy as np

from metareason_ros.core.world.robot import Robot, point_in_polygon
from metareason_ros.core.world.workspace import Workspace

_EPS = 1e-9


def squares_touch_polygon(cx: np.ndarray, cy: np.ndarray, half: float,
                          poly: np.ndarray) -> np.ndarray:
    """Does the closed axis-aligned square of half-width ``half`` at each centre meet ``poly``?

    Exact (separating-axis test of each edge against each square, plus centre-in-polygon for
    squares that lie wholly inside), vectorised over all centres.
    """
    cx = np.asarray(cx, dtype=float).ravel()
    cy = np.asarray(cy, dtype=float).ravel()
    inside = point_in_polygon(np.column_stack((cx, cy)), poly)
    ax, ay = poly[:, 0][None, :], poly[:, 1][None, :]
    bx, by = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    X, Y = cx[:, None], cy[:, None]
    h = half + _EPS
    bbox = ((np.minimum(ax, bx) <= X + h) & (np.maximum(ax, bx) >= X - h)
            & (np.minimum(ay, by) <= Y + h) & (np.maximum(ay, by) >= Y - h))
    nx, ny = by - ay, ax - bx
    dist = np.abs(nx * (X - ax) + ny * (Y - ay))
    reach = h * (np.abs(nx) + np.abs(ny))
    edge_hit = bbox & (dist <= reach + _EPS)
    return inside | edge_hit.any(axis=1)


def _footprint_box(ws: Workspace, robot: Robot, x: float, y: float, yaw: float):
    """The footprint at a pose in cell units (u, v) and the inclusive cell box (c0, r0, c1, r1)
    any touched cell lies in: one cell of slack each side, as a square that only touches the
    footprint's edge counts."""
    poly = robot.transformed(x, y, yaw)
    u = (poly[:, 0] - ws.origin_x) / ws.resolution
    v = (poly[:, 1] - ws.origin_y) / ws.resolution
    return u, v, (math.floor(u.min()) - 1, math.floor(v.min()) - 1,
                  math.floor(u.max()) + 1, math.floor(v.max()) + 1)


def touched_cells(ws: Workspace, robot: Robot, x: float, y: float, yaw: float):
    """All grid cells (cols, rows; possibly outside the grid) the footprint at a pose touches."""
    u, v, (c0, r0, c1, r1) = _footprint_box(ws, robot, x, y, yaw)
    cc, rr = np.meshgrid(np.arange(c0, c1 + 1), np.arange(r0, r1 + 1))
    cc, rr = cc.ravel(), rr.ravel()
    hit = squares_touch_polygon(cc + 0.5, rr + 0.5, 0.5, np.column_stack((u, v)))
    return cc[hit], rr[hit]


def exact_collides(ws: Workspace, robot: Robot, x: float, y: float, yaw: float) -> bool:
    """Reference check: True if the footprint touches an occupied cell or leaves the map.

    The answer of ``touched_cells`` (does any touched cell lie outside or occupied?), with the
    polygon test run on only those cells of the footprint's box that are outside or occupied:
    the test is per cell, so the answer is the same, and most cells of a box are free."""
    u, v, (c0, r0, c1, r1) = _footprint_box(ws, robot, x, y, yaw)
    ci0, ci1 = max(c0, 0), min(c1, ws.width - 1)
    ri0, ri1 = max(r0, 0), min(r1, ws.height - 1)
    rr, cc = np.nonzero(ws.occupied[ri0:ri1 + 1, ci0:ci1 + 1]) if ci0 <= ci1 and ri0 <= ri1 \
        else (np.zeros(0, int), np.zeros(0, int))
    rr, cc = rr + ri0, cc + ci0
    if (c0, r0, c1, r1) != (ci0, ri0, ci1, ri1):  # the box leaves the map: its outside cells
        oc, orow = np.meshgrid(np.arange(c0, c1 + 1), np.arange(r0, r1 + 1))
        out = (oc < 0) | (orow < 0) | (oc >= ws.width) | (orow >= ws.height)
        cc, rr = np.concatenate((cc, oc[out])), np.concatenate((rr, orow[out]))
    if len(cc) == 0:
        return False
    return bool(squares_touch_polygon(cc + 0.5, rr + 0.5, 0.5, np.column_stack((u, v))).any())


def interpolate_se2(a, b, step_xy: float, step_yaw: float) -> np.ndarray:
    """Poses from a to b (inclusive) no further apart than the steps; yaw the short way round."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    dyaw = _wrap(b[2] - a[2])
    n = max(1, int(math.ceil(max(math.hypot(dx, dy) / step_xy, abs(dyaw) / step_yaw))))
    s = np.linspace(0.0, 1.0, n + 1)
    return np.column_stack((a[0] + s * dx, a[1] + s * dy, _wrap(a[2] + s * dyaw)))




def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


FREE, UNCERTAIN, BLOCKED = 0, 1, 2
# Maps of more states than this (cells x yaw bins: 512 x 512 cells at 64 bins) are built in
# band mode: a 64-bin cube of a 1 M-cell map is 64 MB and takes seconds of FFTs, band mode's
# structures are 4 bytes a cell and linear in the map. The paper's 500 x 500 maps stay cubes.
BAND_MODE_STATES = 512 * 512 * 64
_TILE = 16  # cells: the unit of an incremental update's re-classification
# numba's default (workqueue) threading layer must not run parallel kernels from two threads at
# once (a worker builds the next map on one thread while it plans on another).
_PARALLEL = threading.Lock()


@dataclass(frozen=True)
class CSpaceMap:
    """A configuration-space map: each (yaw bin, cell) is FREE, UNCERTAIN or BLOCKED.

    FREE: every pose in the (yaw bin, cell) is collision-free. BLOCKED: every pose collides.
    UNCERTAIN poses get the exact polygon check (compiled), so the checker is exact for every
    state while most states cost one lookup.

    Two storage modes with the same classes (tested equal on every state):
    ``cube``: the classes stored as a uint8 cube (n_yaw, h, w), built by batched FFT
    correlation of the grid with each bin's masks; for maps up to BAND_MODE_STATES states.
    ``band``: per cell one byte, FREE or BLOCKED at every yaw (decided by a union and an
    intersection of the bins' masks) or BAND; a band cell's class per bin is computed when
    asked from the bins' masks as row runs over a row prefix sum of the grid (one subtraction
    a run). Linear in the map, a few bytes a cell, and updated incrementally (``update``).
    ``cmap`` is the tuple the compiled kernels take (see ``_kernels``).
    """

    cmap: tuple
    occupied: np.ndarray  # uint8 (height, width), for the exact fallback
    footprint: np.ndarray  # (N, 2) metres
    resolution: float
    origin_x: float
    origin_y: float
    margin: float  # cells: the footprint is grown by this much for planning (see motion_step)
    sub_angles: int = 4

    @property
    def n_yaw(self) -> int:
        return int(self.cmap[3].shape[0] - 1)

    @property
    def mode(self) -> str:
        return "cube" if self.cmap[0].shape[1] > 0 else "band"

    @property
    def shape(self) -> tuple:
        """(n_yaw, height, width) of the state lattice."""
        return (self.n_yaw, *self.occupied.shape)

    @property
    def nbytes(self) -> int:
        """Bytes of the structures the checkers read (classes, prefix sums, runs, grid)."""
        return int(sum(a.nbytes for a in self.cmap[:11]) + self.occupied.nbytes)

    @functools.cached_property
    def cube(self) -> np.ndarray:
        """The classes as a uint8 cube (n_yaw, h, w); materialised once in band mode (n_yaw
        bytes a cell: for the lattice optimum and other whole-cube readers of small maps)."""
        if self.mode == "cube":
            return self.cmap[0]
        from metareason_ros.core.world import _band_kernels as bk  # lazy: pulls numba (~0.25 s)

        with _PARALLEL:
            cube = bk.materialise(self.cmap, *self.occupied.shape)
        cube.setflags(write=False)
        return cube

    @property
    def motion_step(self) -> float:
        """Metres any footprint point may move between two checked states of a motion.

        The planner's footprint is grown by half of it, so the swept volume between two free
        checked states is free too: paths verify under the exact check at any density.
        """
        return 2.0 * self.margin * self.resolution

    def passable(self) -> np.ndarray:
        """Cells where some pose of some yaw bin is not BLOCKED: the projection of the free
        C-space onto the plane. Every pose of a collision-free path lies in one, so a shortest
        route over them is a relaxation of the planning problem (a lower bound of its length).
        Computed once per map (read-only; the planning worker warms it with the map's build)."""
        cached = self.__dict__.get("_passable")
        if cached is not None:
            return cached
        if self.mode == "cube":
            out = self.cmap[0].min(axis=0) < BLOCKED
        else:
            from metareason_ros.core.world import _band_kernels as bk  # lazy: pulls numba

            with _PARALLEL:
                out = bk.passable_cells(self.cmap, *self.occupied.shape)
        out.setflags(write=False)
        self.__dict__["_passable"] = out
        return out

    @property
    def radius(self) -> float:
        return float(np.max(np.hypot(self.footprint[:, 0], self.footprint[:, 1])))

    @classmethod
    def build(cls, ws: Workspace, robot: Robot, n_yaw: int = 64, sub_angles: int = 4,
              margin: float = 0.25, mode: str = "auto") -> "CSpaceMap":
        """The map's classes for ``robot``; ``mode`` 'cube', 'band' or 'auto' (band beyond
        BAND_MODE_STATES states)."""
        if mode == "auto":
            mode = "band" if ws.width * ws.height * n_yaw > BAND_MODE_STATES else "cube"
        if mode not in ("cube", "band"):
            raise ValueError(f"mode must be 'auto', 'cube' or 'band', got {mode!r}")
        check_margin(margin)
        geo = _cached_masks(robot, ws.resolution, n_yaw, sub_angles, margin)
        occ = np.ascontiguousarray(ws.occupied, dtype=np.uint8)
        if mode == "cube":
            h, w = occ.shape
            radius = geo.radius
            pad = np.ones((h + 2 * radius, w + 2 * radius), dtype=np.float32)
            pad[radius:radius + h, radius:radius + w] = occ
            hit_outer = _correlate_any(pad, geo.outer, h, w)
            hit_inner = _correlate_any(pad, geo.inner, h, w)
            cube = np.where(hit_inner, BLOCKED,
                            np.where(hit_outer, UNCERTAIN, FREE)).astype(np.uint8)
            del hit_outer, hit_inner, pad
            cube.setflags(write=False)
            cells, pref = np.zeros((0, 0), np.uint8), np.zeros((0, 0), np.uint16)
        else:
            cube = np.zeros((n_yaw, 0, 0), np.uint8)
            pref = _row_prefix(occ, geo.radius)
            cells = np.empty(occ.shape, dtype=np.uint8)
            _classify(geo, pref, cells, None)
        runs = geo.cube_runs() if mode == "cube" else geo.runs
        return cls((cube, cells, pref) + runs + (geo.radius,), occ,
                   np.ascontiguousarray(robot.footprint, dtype=float), ws.resolution,
                   ws.origin_x, ws.origin_y, float(margin), int(sub_angles))

    def update(self, ws: Workspace) -> "CSpaceMap":
        """The map of ``ws``, a changed version of this map's grid: ``self`` when nothing
        changed; in band mode only the prefix rows of changed rows and the cells within the
        masks' reach of a changed cell (whole tiles of 16 x 16) are recomputed, the rest is
        copied. A map of another resolution or origin is built afresh (in this map's mode
        when of the same size)."""
        occ = np.ascontiguousarray(ws.occupied, dtype=np.uint8)
        robot = Robot(self.footprint)
        same_frame = (occ.shape == self.occupied.shape and ws.resolution == self.resolution
                      and ws.origin_x == self.origin_x and ws.origin_y == self.origin_y)
        if not same_frame:  # the same storage for a map of the same size
            mode = self.mode if occ.shape == self.occupied.shape else "auto"
            return CSpaceMap.build(ws, robot, self.n_yaw, self.sub_angles, self.margin, mode)
        changed = occ != self.occupied
        if not changed.any():
            return self
        if self.mode == "cube":
            return CSpaceMap.build(ws, robot, self.n_yaw, self.sub_angles, self.margin,
                                   mode="cube")
        from metareason_ros.core.world import _band_kernels as bk  # lazy: pulls numba (~0.25 s)

        geo = _cached_masks(robot, self.resolution, self.n_yaw, self.sub_angles, self.margin)
        R = geo.radius
        rows = np.flatnonzero(changed.any(axis=1)) + R
        pref = self.cmap[2].copy()
        with _PARALLEL:
            bk.fill_row_prefix(occ, R, pref, rows.astype(np.int64))
        cells = self.cmap[1].copy()
        _classify(geo, pref, cells, _changed_rects(changed, R))
        return CSpaceMap((self.cmap[0], cells, pref) + self.cmap[3:], occ, self.footprint,
                         self.resolution, self.origin_x, self.origin_y, self.margin,
                         self.sub_angles)

    # The arrays of cmap[:11] and the grid, by file name, for sharing between processes.
    _SHARED = ("cube", "cells", "pref", "optr", "ody", "ox0", "ox1", "iptr", "idy", "ix0", "ix1")

    def save_shared(self, directory: str) -> None:
        """Write the structures as .npy files into ``directory`` (a RAM-backed /dev/shm folder),
        for ``load_shared`` in other processes: one copy in memory for all of them."""

        for name, a in zip(self._SHARED, self.cmap[:11]):
            np.save(os.path.join(directory, f"{name}.npy"), np.ascontiguousarray(a))
        np.save(os.path.join(directory, "occupied.npy"), self.occupied)
        with open(os.path.join(directory, "meta.json"), "w", encoding="utf-8") as f:
            json.dump({"R": int(self.cmap[11]), "footprint": self.footprint.tolist(),
                       "resolution": self.resolution, "origin_x": self.origin_x,
                       "origin_y": self.origin_y, "margin": self.margin,
                       "sub_angles": self.sub_angles}, f)

    @classmethod
    def load_shared(cls, directory: str) -> "CSpaceMap":
        """The map ``save_shared`` wrote, its arrays memory-mapped (MAP_SHARED): every process
        that loads it reads the same pages. Nothing writes them (``update`` copies first)."""

        with open(os.path.join(directory, "meta.json"), encoding="utf-8") as f:
            meta = json.load(f)
        arrays = tuple(np.load(os.path.join(directory, f"{name}.npy"), mmap_mode="r+")
                       for name in cls._SHARED)
        occ = np.load(os.path.join(directory, "occupied.npy"), mmap_mode="r+")
        return cls(arrays + (int(meta["R"]),), occ, np.asarray(meta["footprint"], dtype=float),
                   float(meta["resolution"]), float(meta["origin_x"]), float(meta["origin_y"]),
                   float(meta["margin"]), int(meta["sub_angles"]))

    def free_states(self, x, y, yaw) -> np.ndarray:
        """Vectorised exact state check through the fast path: True where collision-free."""
        x, y, yaw = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float),
                                        np.asarray(yaw, float))
        out = _kernels()["states_free"](self.cmap, self.occupied, self.footprint, self.origin_x,
                                        self.origin_y, 1.0 / self.resolution, self.margin,
                                        x.ravel(), y.ravel(), yaw.ravel())
        return out.reshape(x.shape)

    def lookup(self, x, y, yaw) -> np.ndarray:
        """The class (FREE / UNCERTAIN / BLOCKED) per state; BLOCKED off the map."""
        from metareason_ros.core.world import _band_kernels as bk  # lazy: pulls numba (~0.25 s)

        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        col = np.floor((x - self.origin_x) / self.resolution).astype(np.int64)
        row = np.floor((y - self.origin_y) / self.resolution).astype(np.int64)
        n = self.n_yaw
        b = (np.floor((np.asarray(yaw) + np.pi) * (n / (2 * np.pi))).astype(np.int64)) % n
        col, row, b = np.broadcast_arrays(col, row, b)
        out = bk.classes_at(self.cmap, *self.occupied.shape, np.ascontiguousarray(b.ravel()),
                            np.ascontiguousarray(row.ravel()), np.ascontiguousarray(col.ravel()))
        return out.reshape(col.shape)

    def motion_free(self, a, b) -> bool:
        """The planner's motion check between two poses (grown footprint, bounded steps)."""
        return _kernels()["motion_free"](self.cmap, self.occupied, self.footprint, self.origin_x,
                                         self.origin_y, 1.0 / self.resolution, self.margin,
                                         self.radius, self.motion_step, *a, *b) > 0

    def stretch_free(self, a, b) -> bool:
        """A stretch a returned path adds (the last one to an exact goal): as strict as the
        planner's own motions (``motion_free``: grown footprint, bounded steps), and free under
        the exact check of the true footprint at its samples (``path_free``)."""
        return self.motion_free(a, b) and self.path_free(np.array([a, b], dtype=float))

    def kernel_args(self) -> tuple:
        """(cmap, occupied, footprint, origin_x, origin_y, 1 / resolution, margin, radius,
        motion_step): the leading arguments of the compiled motion and search kernels."""
        return (self.cmap, self.occupied, self.footprint, self.origin_x, self.origin_y,
                1.0 / self.resolution, self.margin, self.radius, self.motion_step)

    def path_free(self, poses: np.ndarray, step: float | None = None) -> bool:
        """Exact check (true footprint) of a piecewise path; no footprint point moves more
        than ``step`` metres (default res / 4) between checked poses."""
        poses = np.ascontiguousarray(poses, dtype=float)
        step = step or self.resolution / 4
        return bool(_kernels()["path_exact_free"](self.occupied, self.footprint, self.origin_x,
                                                   self.origin_y, 1.0 / self.resolution,
                                                   self.radius, poses, step))


def check_margin(margin) -> float:
    """The planning margin in cells, or ValueError: it must be finite and > 0 (motions are
    checked at steps of 2 x margin cells, so 0 would never end; below 0 the grown footprint
    would shrink and accept motions through walls)."""
    try:
        m = float(margin)
    except (TypeError, ValueError):
        m = math.nan
    if not (math.isfinite(m) and 0.0 < m <= 4.0):
        raise ValueError(f"margin: {margin!r} cells must be a number in (0, 4] (the default "
                         "0.25 grows the footprint by a quarter cell)")
    return m


def _row_prefix(occ: np.ndarray, R: int) -> np.ndarray:
    from metareason_ros.core.world import _band_kernels as bk  # lazy: pulls numba (~0.25 s)

    h, w = occ.shape
    dtype = np.uint16 if w + 2 * R < np.iinfo(np.uint16).max else np.int32
    pref = np.empty((h + 2 * R, w + 2 * R + 1), dtype=dtype)
    with _PARALLEL:
        return bk.fill_row_prefix(occ, R, pref, np.arange(h + 2 * R, dtype=np.int64))


def _classify(geo: "_Masks", pref: np.ndarray, cells: np.ndarray, rects) -> None:
    """Cell classes everywhere (``rects`` None) or on the rectangles (r0, r1, c0, c1)."""
    from metareason_ros.core.world import _band_kernels as bk  # lazy: pulls numba (~0.25 s)

    runs = (pref, geo.radius, *geo.union_runs, *geo.inter_runs, cells)
    with _PARALLEL:
        if rects is None:
            bk.classify_cells(*runs)
        elif len(rects):
            bk.classify_rects(*runs, np.asarray(rects, dtype=np.int64).reshape(-1, 4))


def _changed_rects(changed: np.ndarray, R: int) -> list:
    """Row-merged rectangles of the tiles within R cells of a changed cell."""
    h, w = changed.shape
    T = _TILE
    th, tw = -(-h // T), -(-w // T)
    pad = np.zeros((th * T, tw * T), dtype=bool)
    pad[:h, :w] = changed
    tiles = pad.reshape(th, T, tw, T).any(axis=(1, 3))
    reach = -(-R // T)
    grown = tiles.copy()
    for d in range(1, reach + 1):  # grow by ``reach`` tiles in each direction
        grown[d:, :] |= tiles[:-d, :]
        grown[:-d, :] |= tiles[d:, :]
    tiles = grown.copy()
    for d in range(1, reach + 1):
        grown[:, d:] |= tiles[:, :-d]
        grown[:, :-d] |= tiles[:, d:]
    rects = []
    for i in range(th):
        j = 0
        while j < tw:
            if grown[i, j]:
                k = j
                while k + 1 < tw and grown[i, k + 1]:
                    k += 1
                rects.append((i * T, min((i + 1) * T, h), j * T, min((k + 1) * T, w)))
                j = k
            j += 1
    return rects


def _correlate_any(pad: np.ndarray, masks: np.ndarray, h: int, w: int) -> np.ndarray:
    """out[b, r, c] = any occupied pad cell under mask b centred on grid cell (r, c)."""
    import scipy.fft  # scipy submodules: 0.2-0.6 s, only where used

    k = masks.shape[1]
    shape = (pad.shape[0] + k - 1, pad.shape[1] + k - 1)
    shape = tuple(scipy.fft.next_fast_len(s, real=True) for s in shape)
    f_occ = scipy.fft.rfft2(pad, s=shape, workers=-1)
    out = np.empty((masks.shape[0], h, w), dtype=bool)
    for start in range(0, masks.shape[0], 8):  # batches bound the spectra's memory
        # Correlation is convolution with the flipped mask; grid cell (r, c) sits at
        # pad (r + radius, c + radius), so its sum lands at full (r + k - 1, c + k - 1).
        flipped = np.ascontiguousarray(masks[start:start + 8, ::-1, ::-1], dtype=np.float32)
        f_m = scipy.fft.rfft2(flipped, s=shape, axes=(-2, -1), workers=-1)
        full = scipy.fft.irfft2(f_occ[None] * f_m, s=shape, axes=(-2, -1), workers=-1)
        out[start:start + 8] = full[:, k - 1:k - 1 + h, k - 1:k - 1 + w] > 0.5
    return out


_MASKS: dict = {}


@dataclass(frozen=True)
class _Masks:
    """A robot's yaw-bin masks at one resolution; their row runs for band mode on demand."""

    outer: np.ndarray  # bool (n_yaw, k, k), k = 2 radius + 1
    inner: np.ndarray
    radius: int

    @functools.cached_property
    def runs(self) -> tuple:
        """(optr, ody, ox0, ox1, iptr, idy, ix0, ix1): every bin's outer and inner runs."""
        from metareason_ros.core.world import _band_kernels as bk  # lazy: pulls numba (~0.25 s)

        return bk.mask_runs(self.outer) + bk.mask_runs(self.inner)

    @functools.cached_property
    def union_runs(self) -> tuple:
        """(dy, x0, x1) of every bin's outer and inner offsets together."""
        from metareason_ros.core.world import _band_kernels as bk  # lazy: pulls numba (~0.25 s)

        return bk.mask_runs((self.outer | self.inner).any(axis=0)[None])[1:]

    @functools.cached_property
    def inter_runs(self) -> tuple:
        """(dy, x0, x1) of the offsets inside every bin's inner mask."""
        from metareason_ros.core.world import _band_kernels as bk  # lazy: pulls numba (~0.25 s)

        return bk.mask_runs(self.inner.all(axis=0)[None])[1:]

    def cube_runs(self) -> tuple:
        """Empty runs with ``n_yaw + 1`` pointers: a cube-mode map's kernel tuple needs no
        runs, only the bin count, and so never loads the band kernels."""
        n = self.outer.shape[0]
        ptr, empty = np.zeros(n + 1, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return (ptr, empty, empty, empty, ptr, empty, empty, empty)


def _cached_masks(robot: Robot, resolution: float, n_yaw: int, sub_angles: int,
                  margin: float) -> _Masks:
    """Masks depend on the robot and resolution only: many maps (a dataset) share them."""
    key = (robot.footprint.tobytes(), float(resolution), n_yaw, sub_angles, float(margin))
    if key not in _MASKS:
        if len(_MASKS) > 8:
            _MASKS.clear()
        _MASKS[key] = _Masks(*yaw_bin_masks_compiled(robot, resolution, n_yaw, sub_angles,
                                                     margin))
    return _MASKS[key]


def _mask_geometry(robot: Robot, resolution: float, n_yaw: int, sub_angles: int,
                   margin: float):
    """(footprint in cells, chord between sub-angle samples, outer half-width, mask radius)."""
    rho = robot.circumscribed_radius / resolution
    half_gap = 2 * np.pi / n_yaw / (2 * sub_angles)
    chord = 2 * rho * math.sin(half_gap / 2) * 1.0001 + 1e-6
    radius = int(math.ceil(rho + 1.0 + chord + margin)) + 1
    return robot.footprint / resolution, chord, 1.0 + chord + margin, radius


def yaw_bin_masks_compiled(robot: Robot, resolution: float, n_yaw: int, sub_angles: int,
                           margin: float = 0.0):
    """Same masks as ``yaw_bin_masks`` (a hair more conservative), compiled: ~20x faster."""
    from metareason_ros.core.world import _kernels  # lazy: pulls numba (~0.25 s)

    fp, chord, half_out, radius = _mask_geometry(robot, resolution, n_yaw, sub_angles, margin)
    outer, inner = _kernels.yaw_bin_masks(np.ascontiguousarray(fp), n_yaw, sub_angles,
                                          half_out, chord, radius)
    return outer, inner, radius


def yaw_bin_masks(robot: Robot, resolution: float, n_yaw: int, sub_angles: int,
                  margin: float = 0.0):
    """Per yaw bin, the integer cell offsets the footprint may touch (outer) and surely touches
    (inner), for any yaw in the bin and any reference point in the cell; returns (outer, inner,
    radius).

    Outer: the closed square of half-width 1 cell about offset o meets P(yaw) for a sample yaw,
    inflated by the rotation chord between samples and by the planning ``margin`` (cells). Inner: o lies inside P(yaw) with a margin
    of that chord for every sample, hence inside P(yaw) for every yaw of the bin; the occupied
    cell at o then holds the point o + delta of the footprint whatever the reference offset delta.
    """
    fp, chord, half_out, radius = _mask_geometry(robot, resolution, n_yaw, sub_angles, margin)
    bin_width = 2 * np.pi / n_yaw
    half_gap = bin_width / (2 * sub_angles)
    offs = np.arange(-radius, radius + 1)
    ox, oy = np.meshgrid(offs, offs)
    pts = np.column_stack((ox.ravel(), oy.ravel())).astype(float)
    outer = np.zeros((n_yaw, len(offs), len(offs)), dtype=bool)
    inner = np.zeros_like(outer)
    for b in range(n_yaw):
        lo = -np.pi + b * bin_width
        acc_out = np.zeros(len(pts), dtype=bool)
        acc_in = np.ones(len(pts), dtype=bool)
        for k in range(sub_angles):
            yaw = lo + (2 * k + 1) * half_gap
            c, s = math.cos(yaw), math.sin(yaw)
            poly = np.column_stack((c * fp[:, 0] - s * fp[:, 1], s * fp[:, 0] + c * fp[:, 1]))
            acc_out |= squares_touch_polygon(pts[:, 0], pts[:, 1], half_out, poly)
            acc_in &= point_in_polygon(pts, poly) & (_boundary_distance(pts, poly) > chord)
        outer[b] = acc_out.reshape(ox.shape)
        inner[b] = acc_in.reshape(ox.shape)
    return outer, inner, radius


def _boundary_distance(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a = poly[None, :, :]
    ab = np.roll(poly, -1, axis=0)[None, :, :] - a
    ap = pts[:, None, :] - a
    t = np.clip(np.sum(ap * ab, axis=2) / np.sum(ab * ab, axis=2), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.sqrt(np.min(np.sum(d * d, axis=2), axis=1))


def _kernels() -> dict:
    """The compiled hot paths (module ``_kernels``, compiled on first use, cached by numba)."""
    from metareason_ros.core.world import _kernels as k  # lazy: pulls numba (~0.25 s)

    return {"exact_free": k.exact_free, "state_free": k.state_free,
            "states_free": k.states_free, "motion_free": k.motion_free,
            "path_exact_free": k.path_exact_free}


def kernels() -> dict:
    """The compiled kernels: exact_free, state_free, states_free, motion_free, path_exact_free."""
    return _kernels()
