"""Synthetic robot maps at building and campus scale, for the map benchmark and tests.

``building``: rooms of ``room_m`` metres on a side with walls of ``wall_m`` and one door of
``door_m`` in every wall between two rooms, an outer wall around all. ``scattered``: an open
floor with small rectangular obstacles (furniture, pillars) covering about ``fill`` of it.
Both are seeded and return a :class:`~metareason_ros.core.world.workspace.Workspace`.
"""
from __future__ import annotations

import numpy as np

from metareason_ros.core.world.workspace import Workspace


def building(side: int, resolution: float = 0.05, *, room_m: float = 8.0, wall_m: float = 0.15,
             door_m: float = 1.0, seed: int = 0) -> Workspace:
    """A ``side`` x ``side`` cell floor plan of square rooms with a door in every inner wall."""
    rng = np.random.default_rng(seed)
    occ = np.zeros((side, side), dtype=bool)
    room, wall = max(int(round(room_m / resolution)), 4), max(int(round(wall_m / resolution)), 1)
    door = max(int(round(door_m / resolution)), 1)
    lines = list(range(0, side, room)) + [side - wall]
    for k in lines:
        occ[k:k + wall, :] = True
        occ[:, k:k + wall] = True
    inner = [k for k in lines if 0 < k < side - wall]
    for k in inner:  # a door in each wall segment between two rooms
        for a in range(0, side, room):
            b = min(a + room, side)
            lo, hi = a + wall + 1, b - door - 1
            if hi <= lo:
                continue
            d = int(rng.integers(lo, hi))
            occ[k:k + wall, d:d + door] = False  # horizontal wall at row k
            d = int(rng.integers(lo, hi))
            occ[d:d + door, k:k + wall] = False  # vertical wall at column k
    return Workspace(occ, resolution)


def scattered(side: int, resolution: float = 0.05, *, fill: float = 0.05,
              size_m: tuple = (0.2, 1.0), seed: int = 0) -> Workspace:
    """A ``side`` x ``side`` cell open floor with random rectangles covering about ``fill``."""
    rng = np.random.default_rng(seed)
    occ = np.zeros((side, side), dtype=bool)
    lo, hi = (max(int(round(s / resolution)), 1) for s in size_m)
    mean_area = ((lo + hi) / 2.0) ** 2
    for _ in range(int(fill * side * side / mean_area)):
        h, w = rng.integers(lo, hi + 1, 2)
        r, c = rng.integers(0, side, 2)
        occ[r:r + h, c:c + w] = True
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return Workspace(occ, resolution)


def change(ws: Workspace, fraction: float = 0.01, *, seed: int = 0,
           blob_m: float = 1.0) -> Workspace:
    """``ws`` with about ``fraction`` of its cells flipped, in square blobs of ``blob_m``
    (obstacles that appeared or went): a map update as a costmap or a SLAM map sees it."""
    rng = np.random.default_rng(seed)
    occ = ws.occupied.copy()
    h, w = occ.shape
    blob = max(int(round(blob_m / ws.resolution)), 1)
    for _ in range(max(int(fraction * h * w / (blob * blob)), 1)):
        r, c = int(rng.integers(0, max(h - blob, 1))), int(rng.integers(0, max(w - blob, 1)))
        occ[r:r + blob, c:c + blob] = ~occ[r:r + blob, c:c + blob]
    return Workspace(occ, ws.resolution, ws.origin_x, ws.origin_y)
