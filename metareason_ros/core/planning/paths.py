"""Paths a controller can follow: the planner's sparse waypoints made dense and ending at the goal.

OMPL returns a handful of waypoints that end anywhere within the goal tolerance. A local
planner (Nav2's controllers, a pure-pursuit follower) wants poses no further apart than about a
map cell, each with the orientation the robot has there, and the last pose exactly the goal it
asked for. The yaw of each pose is the planned state's yaw interpolated the short way round,
which is the orientation the collision check verified (for a non-circular footprint the
direction of travel is not). The caller checks the result with the exact footprint check.
"""
from __future__ import annotations

import math

import numpy as np

YAW_STEP = 2 * math.pi / 64  # one yaw bin of the C-space map: rotations as smooth as the check


def _wrap(a):
    return (np.asarray(a, dtype=float) + np.pi) % (2 * np.pi) - np.pi


def with_goal(poses: np.ndarray, goal, tol: float = 1e-9) -> np.ndarray:
    """``poses`` with the exact ``goal`` (x, y, yaw) as the last pose (replacing a last pose that
    already equals it)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    g = np.asarray(goal, dtype=float).reshape(1, 3)
    if len(poses) and np.hypot(*(poses[-1, :2] - g[0, :2])) <= tol and \
            abs(float(_wrap(poses[-1, 2] - g[0, 2]))) <= tol:
        poses = poses[:-1]
    return np.vstack((poses, g))


def densify(poses: np.ndarray, step: float, yaw_step: float = YAW_STEP) -> np.ndarray:
    """Poses along the piecewise path through ``poses``, consecutive ones at most ``step``
    metres and ``yaw_step`` radians apart; every input pose is kept, in order; yaw turns the
    short way round. Vectorised: one ``np.repeat`` over all segments."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"path_resolution: must be a finite number > 0 (m), got {step}")
    if len(poses) < 2:
        return poses.copy()
    d = np.diff(poses, axis=0)
    d[:, 2] = _wrap(d[:, 2])
    n = np.maximum(1, np.ceil(np.maximum(np.hypot(d[:, 0], d[:, 1]) / step,
                                         np.abs(d[:, 2]) / yaw_step)).astype(np.int64))
    seg = np.repeat(np.arange(len(d)), n)
    frac = (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    out = poses[seg] + frac[:, None] * d[seg]
    out[:, 2] = _wrap(out[:, 2])
    return np.vstack((out, poses[-1:]))


def max_gap(poses: np.ndarray) -> float:
    """The largest distance in metres between consecutive positions (0 for < 2 poses)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    if len(poses) < 2:
        return 0.0
    return float(np.max(np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))))
