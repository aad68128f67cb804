"""The fast checker against the exact polygon check: conservative, and rarely over-cautious."""
import math
import os
import zlib

import numpy as np
import pytest

from metareason_ros.core.world.collision import (BLOCKED, FREE, CSpaceMap, exact_collides,
                                                 squares_touch_polygon, touched_cells)
from metareason_ros.offline.generation.distributions import two_passages
from metareason_ros.core.world.robot import Robot
from metareason_ros.core.world.workspace import Workspace

# CI runs 24,000 states over three maps; METAREASON_PROPERTY_STATES=120000 for the full test.
N_STATES = int(os.environ.get("METAREASON_PROPERTY_STATES", "24000"))


def _forest(seed, res=1.0, size=500):
    rng = np.random.default_rng(seed)
    n = int(size / res)
    yy, xx = np.mgrid[0:n, 0:n] * res
    occ = np.zeros((n, n), bool)
    for _ in range(40):
        cx, cy, r = rng.uniform(0, size), rng.uniform(0, size), rng.uniform(4, 18)
        occ |= (xx - cx) ** 2 + (yy - cy) ** 2 < r * r
    return Workspace(occ, res, -50.0, 20.0)


def _blocks(seed):
    rng = np.random.default_rng(seed)
    occ = np.zeros((400, 400), bool)
    for _ in range(60):
        x, y = rng.integers(0, 390, 2)
        occ[y:y + rng.integers(2, 25), x:x + rng.integers(2, 25)] = True
    return Workspace(occ, 1.25)


MAPS = {"two_passages": lambda: two_passages(5).workspace, "forest_0.5m": lambda: _forest(1, 0.5),
        "blocks_1.25m": lambda: _blocks(2)}


@pytest.mark.parametrize("name", sorted(MAPS))
def test_fast_checker_is_conservative_and_tight(name):
    ws = MAPS[name]()
    robot = Robot.l_shape()
    cs = CSpaceMap.build(ws, robot)
    # a stable seed per map: hash() of a str changes with every process (PYTHONHASHSEED)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    n = N_STATES // len(MAPS)
    xmin, ymin, xmax, ymax = ws.bounds
    x = rng.uniform(xmin, xmax, n)
    y = rng.uniform(ymin, ymax, n)
    yaw = rng.uniform(-math.pi, math.pi, n)
    fast_free = cs.free_states(x, y, yaw)
    exact = np.array([exact_collides(ws, robot, *p) for p in zip(x, y, yaw)])
    false_free = np.count_nonzero(fast_free & exact)
    truly_free = np.count_nonzero(~exact)
    rejected = np.count_nonzero(~fast_free & ~exact)
    assert truly_free > n * 0.2, "the map should leave room to move"
    assert false_free == 0, f"{false_free} states called free that collide"
    assert rejected / truly_free <= 0.03, f"rejects {rejected / truly_free:.1%} of free states"
    # The cube's sure classes are right too (they skip the exact check).
    cls = cs.lookup(x, y, yaw)
    assert not np.any((cls == FREE) & exact)
    assert not np.any((cls == BLOCKED) & ~exact)


def test_exact_check_known_cases():
    ws = Workspace(np.zeros((100, 100), bool), 1.0)
    robot = Robot([(-5, -5), (5, -5), (5, 5), (-5, 5)])
    assert not exact_collides(ws, robot, 50, 50, 0.0)
    assert exact_collides(ws, robot, 3, 50, 0.0)  # sticks out of the map
    assert exact_collides(ws, robot, 5.0, 50, 0.0)  # touches the map's edge: closed sets
    occ = np.zeros((100, 100), bool)
    occ[50, 60] = True  # cell [60, 61] x [50, 51]
    ws2 = Workspace(occ, 1.0)
    assert exact_collides(ws2, robot, 55.0, 50.5, 0.0)  # robot edge at x = 60 touches
    assert not exact_collides(ws2, robot, 54.9, 50.5, 0.0)
    assert exact_collides(ws2, robot, 60.5, 50.5, 0.3)  # obstacle wholly inside the footprint


def test_exact_check_is_the_answer_of_its_touched_cells():
    """exact_collides tests only the outside or occupied cells of the footprint's box: the same
    answer as asking whether any cell touched_cells returns is outside or occupied."""
    robot = Robot.l_shape()
    for name in sorted(MAPS):
        ws = MAPS[name]()
        rng = np.random.default_rng(zlib.crc32(name.encode()) + 1)
        xmin, ymin, xmax, ymax = ws.bounds
        n = 150  # half of them near or beyond the map's edge
        x = np.r_[rng.uniform(xmin, xmax, n), rng.uniform(xmin - 40, xmin + 40, n)]
        y = np.r_[rng.uniform(ymin, ymax, n), rng.uniform(ymin - 40, ymax + 40, n)]
        yaw = rng.uniform(-math.pi, math.pi, 2 * n)
        for pose in zip(x, y, yaw):
            cols, rows = touched_cells(ws, robot, *pose)
            out = (cols < 0) | (rows < 0) | (cols >= ws.width) | (rows >= ws.height)
            expected = bool(out.any()) or bool(ws.occupied[rows[~out], cols[~out]].any())
            assert exact_collides(ws, robot, *pose) == expected, (name, pose)


def test_square_polygon_test_matches_sampling():
    rng = np.random.default_rng(0)
    poly = Robot.l_shape().transformed(0, 0, 0.7)
    cx, cy = rng.uniform(-40, 40, 3000), rng.uniform(-40, 40, 3000)
    hit = squares_touch_polygon(cx, cy, 0.5, poly)
    from metareason_ros.core.world.robot import point_in_polygon

    # A dense sample of each square: any sample inside the polygon implies a hit.
    g = np.linspace(-0.5, 0.5, 9)
    gx, gy = np.meshgrid(g, g)
    for i in range(0, 3000, 7):
        pts = np.column_stack((cx[i] + gx.ravel(), cy[i] + gy.ravel()))
        if point_in_polygon(pts, poly).any():
            assert hit[i]


def test_motion_check_rejects_a_wall_crossing_and_paths_verify():
    occ = np.zeros((200, 200), bool)
    occ[:, 100:104] = True
    ws = Workspace(occ, 1.0)
    cs = CSpaceMap.build(ws, Robot.l_shape())
    assert cs.motion_free((50, 100, 0.0), (60, 120, 1.0))
    assert not cs.motion_free((50, 100, 0.0), (160, 100, 0.0))  # both ends free, wall between
    assert cs.path_free(np.array([(50, 100, 0.0), (60, 120, 1.0)]))
    assert not cs.path_free(np.array([(50, 100, 0.0), (160, 100, 0.0)]))


def _corner_map():
    occ = np.zeros((40, 40), bool)
    occ[20, 20] = True  # one occupied cell: [1.00, 1.05] x [1.00, 1.05] m
    return Workspace(occ, 0.05, 0.0, 0.0), Robot(np.array([[-0.25, -0.2], [0.25, -0.2],
                                                           [0.25, 0.2], [-0.25, 0.2]]))


def _swept_collides(ws, robot, a, b, n=4000) -> bool:
    """The reference: the true footprint at n + 1 poses along the stretch (under 0.1 mm
    apart here), each checked exactly."""
    return any(exact_collides(ws, robot, *(np.asarray(a) + f * (np.asarray(b) - a)))
               for f in np.linspace(0.0, 1.0, n + 1))


def test_an_added_stretch_that_cuts_a_corner_is_refused():
    ws, robot = _corner_map()
    cs = CSpaceMap.build(ws, robot)
    a, b = np.array([0.71575, 0.84225, 0.0]), np.array([0.78375, 0.77425, 0.0])
    assert not exact_collides(ws, robot, *a) and not exact_collides(ws, robot, *b)
    assert _swept_collides(ws, robot, a, b)  # the footprint's corner sweeps the cell
    assert not cs.stretch_free(a, b)
    assert not cs.motion_free(a, b)


def test_stretches_near_the_corner_agree_with_the_swept_reference():
    """Stretches that end on either side of the cell: none that sweeps the cell is called
    free (free ones may be refused: the margin)."""
    ws, robot = _corner_map()
    cs = CSpaceMap.build(ws, robot)
    rng = np.random.default_rng(7)
    hits = sampled_only = 0
    for _ in range(200):
        a = np.array([rng.uniform(0.68, 0.76), rng.uniform(0.80, 0.88), 0.0])
        b = a + np.array([rng.uniform(0.02, 0.1), -rng.uniform(0.02, 0.1), 0.0])
        if exact_collides(ws, robot, *a) or exact_collides(ws, robot, *b):
            continue
        if _swept_collides(ws, robot, a, b, n=300):
            hits += 1
            sampled_only += cs.path_free(np.array([a, b]))
            assert not cs.stretch_free(a, b), (a, b)
    assert hits >= 5  # the sample holds corner cuts ...
    assert sampled_only >= 1  # ... that the sampled exact check alone lets through


@pytest.mark.parametrize("margin", [0, -0.25, math.nan, math.inf, "x"])
def test_margin_is_validated(margin):
    ws, robot = _corner_map()
    with pytest.raises(ValueError, match="margin"):
        CSpaceMap.build(ws, robot, margin=margin)
