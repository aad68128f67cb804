"""Classical normalisers on maps with a known answer."""
import math

import numpy as np

from metareason_ros.core.normalise.normalisers import Geodesic, StraightLine
from metareason_ros.core.world.workspace import Workspace


def test_geodesic_is_the_straight_line_on_an_empty_map():
    ws = Workspace(np.zeros((200, 300), bool), 1.0)
    start, goal = (20.3, 30.0, 0.0), (270.0, 170.6, 1.0)
    expected = math.hypot(270.0 - 20.3, 170.6 - 30.0)
    assert math.isclose(StraightLine().predict(ws, start, goal), expected)
    assert abs(Geodesic(clearance=5.0, max_cells=10**6).predict(ws, start, goal) - expected) < 0.01 * expected


def test_geodesic_through_a_gap_is_the_two_segment_length():
    occ = np.zeros((200, 200), bool)
    occ[:, 100] = True  # a one-cell wall at x in [100, 101]
    occ[90:110, 100] = False  # a gap for y in [90, 110]
    ws = Workspace(occ, 1.0)
    start, goal = (20.0, 20.0, 0.0), (180.0, 20.0, 0.0)
    # Around the gap's lower corners (100, 90) and (101, 90):
    expected = 2 * math.hypot(80.0, 70.0) + 1.0
    got = Geodesic(clearance=0.0, max_cells=10**6).predict(ws, start, goal)
    assert abs(got - expected) < 3.0, (got, expected)
    # With clearance the path keeps away from the corners and is a little longer.
    assert got < Geodesic(clearance=4.0, max_cells=10**6).predict(ws, start, goal) < expected + 15.0


def test_geodesic_falls_back_when_inflation_disconnects():
    occ = np.zeros((100, 100), bool)
    occ[:, 50] = True
    occ[48:52, 50] = False  # a 4 m gap: closed for a 6 m clearance
    ws = Workspace(occ, 1.0)
    start, goal = (10.0, 50.0, 0.0), (90.0, 50.0, 0.0)
    assert math.isclose(Geodesic(clearance=6.0, max_cells=10**6).predict(ws, start, goal), 80.0)
    assert Geodesic(clearance=6.0, max_cells=10**6).length(ws, start, goal) == math.inf


def test_coarsened_march_agrees_with_the_full_grid_on_a_large_map():
    from metareason_ros.offline.generation import distributions

    p = distributions.sample("two_passages", 7)  # 500 x 500: marched on 4 x 4 blocks
    coarse, full = Geodesic(), Geodesic(max_cells=10**7)
    assert coarse.factor(p.workspace) == 4 and full.factor(p.workspace) == 1
    a = coarse.predict(p.workspace, p.start, p.goal)
    b = full.predict(p.workspace, p.start, p.goal)
    # coarse blocks keep up to a block (4 m) further off walls: a few per cent longer
    assert b - 2.0 <= a < 1.05 * b, (a, b)
    assert a >= StraightLine().predict(p.workspace, p.start, p.goal) - 2.0


def test_load_normaliser_names_and_errors(tmp_path):
    import pytest

    from metareason_ros.core.normalise.named import load_normaliser

    assert isinstance(load_normaliser("geodesic"), Geodesic)
    with pytest.raises(ValueError, match="unknown name 'nope'"):
        load_normaliser("nope", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="cnn"):
        load_normaliser("cnn", str(tmp_path))


def test_compiled_march_matches_scipy_edt_mask_and_is_exact_on_a_grid_line():
    """The compiled clearance mask equals the EDT threshold it replaces, on a random map."""
    from scipy import ndimage

    from metareason_ros.core.normalise._fmm import clear_cells, march

    rng = np.random.default_rng(3)
    occ = rng.random((97, 131)) < 0.02
    radius = 4.3
    dist = ndimage.distance_transform_edt(np.pad(~occ, 1, constant_values=False))[1:-1, 1:-1]
    clear, coarse = clear_cells(occ, radius, 3)
    assert np.array_equal(clear, dist > radius)
    H, W = -(-97 // 3), -(-131 // 3)
    pad = np.zeros((H * 3, W * 3), bool)
    pad[:97, :131] = clear
    assert np.array_equal(coarse, pad.reshape(H, 3, W, 3).all(axis=(1, 3)))
    # along a grid line fast marching is exact; it stops once the target is final
    free = np.ones((50, 60), bool)
    field = march(free, 0.5, 10, 5, 10, 45)
    assert math.isclose(field[10, 45], 20.0, rel_tol=1e-9)


def test_footprint_geodesic_is_a_relaxation_that_closes_gaps_the_footprint_cannot_pass():
    from metareason_ros.core.normalise.normalisers import FootprintGeodesic
    from metareason_ros.core.world.robot import Robot

    robot = Robot.circle(3.0)  # needs a gap a little over 6 m (plus the planning margin)
    occ = np.zeros((100, 100), bool)
    occ[:, 50] = True
    start, goal = (10.0, 50.0, 0.0), (90.0, 50.0, 0.0)
    narrow = occ.copy()
    narrow[48:52, 50] = False  # 4 m: closed at every heading
    fg = FootprintGeodesic(robot)
    assert fg.length(Workspace(narrow, 1.0), start, goal) == math.inf
    assert math.isclose(fg.predict(Workspace(narrow, 1.0), start, goal), 80.0)
    wide = occ.copy()
    wide[40:60, 50] = False  # 20 m: open, and the route is the straight line
    got = fg.length(Workspace(wide, 1.0), start, goal)
    assert 79.0 <= got <= 81.0, got
    # on an empty map it is the straight line (cell centres: within a cell)
    ws = Workspace(np.zeros((200, 300), bool), 1.0)
    s, g = (20.3, 30.0, 0.0), (270.0, 170.6, 1.0)
    assert abs(fg.predict(ws, s, g) - math.hypot(270.0 - 20.3, 170.6 - 30.0)) < 2.0


def test_footprint_geodesic_answers_a_problem_again_from_its_memo():
    """train and evaluate ask for every problem once per planner: the second instance answers
    from the process-wide memo without building the C-space map; another robot or another map
    is marched afresh."""
    from metareason_ros.core.normalise.normalisers import FootprintGeodesic
    from metareason_ros.core.world.robot import Robot

    occ = np.zeros((60, 60), bool)
    occ[10:50, 30] = True
    start, goal = (5.0, 30.0, 0.0), (55.0, 30.2, 0.0)
    first = FootprintGeodesic(Robot.circle(1.0)).predict(Workspace(occ, 1.0), start, goal)
    again = FootprintGeodesic(Robot.circle(1.0))
    assert again.predict(Workspace(occ.copy(), 1.0), start, goal) == first
    assert again._cache is None  # answered without a C-space map
    other = FootprintGeodesic(Robot.circle(2.0))
    other.predict(Workspace(occ, 1.0), start, goal)
    assert other._cache is not None
    moved = occ.copy()
    moved[5:55, 30] = True
    longer = again.predict(Workspace(moved, 1.0), start, goal)
    assert again._cache is not None and longer > first + 1.0, (first, longer)


def test_footprint_geodesic_fill_marches_each_new_problem_once_on_a_pool():
    from metareason_ros.core.normalise.normalisers import FootprintGeodesic
    from metareason_ros.core.world.robot import Robot

    problems = []
    for k in range(5):
        occ = np.zeros((60, 60), bool)
        occ[:, 30] = True
        occ[8 + 9 * k:16 + 9 * k, 30] = False  # the gap moves: five different routes
        problems.append((Workspace(occ, 1.0), (5.0, 30.0, 0.0), (55.0, 30.0, 0.0)))
    fg = FootprintGeodesic(Robot.circle(1.5))
    assert fg.fill(problems + problems[:2], workers=2) == 5
    assert fg.fill(problems) == 0
    pooled = [fg.length(*p) for p in problems]
    FootprintGeodesic.forget()
    assert [FootprintGeodesic(Robot.circle(1.5)).length(*p) for p in problems] == pooled
    assert len(set(pooled)) == 5 and all(math.isfinite(v) for v in pooled)


def test_footprint_geodesic_and_the_cnn_floor_on_the_sample_map():
    """The L shape cannot pass the sample map's narrow passage at any heading: the footprint
    geodesic goes the wide way, stays below the lattice optimum, and lifts the shipped CNN's
    prediction to within 5% of it."""
    import os

    import yaml

    from metareason_ros.core.normalise.named import load_normaliser
    from metareason_ros.core.normalise.normalisers import FootprintGeodesic
    from metareason_ros.offline.optimum.lattice import lattice_optimum
    from metareason_ros.core.planning.planner import PlanningContext
    from metareason_ros.data import SAMPLE_MAP

    ws = Workspace.from_yaml(SAMPLE_MAP)
    with open(SAMPLE_MAP, encoding="utf-8") as f:
        meta = yaml.safe_load(f)
    start, goal = meta["start"], meta["goal"]
    optimum = lattice_optimum(PlanningContext(ws), start, goal).cost
    disc = Geodesic().predict(ws, start, goal)
    fg = FootprintGeodesic().predict(ws, start, goal)
    assert disc < 0.8 * optimum  # the disc passes the gap the footprint cannot
    assert 0.97 * optimum <= fg <= optimum, (fg, optimum)
    models = os.path.join(os.path.dirname(__file__), "..", "models")
    cnn = load_normaliser("cnn", models)
    assert isinstance(cnn.floor, FootprintGeodesic)
    net, pred = cnn.predict_net(ws, start, goal), cnn.predict(ws, start, goal)
    assert pred == max(net, cnn.floor.predict(ws, start, goal))
    assert abs(pred - optimum) <= 0.05 * optimum, (net, pred, optimum)


def test_footprint_routes_are_kept_on_disk_for_the_next_command(tmp_path, monkeypatch):
    """A second command (here: an empty memo) reads the routes a first one marched from the
    store, marches only what is new, skips a line cut short, and another robot has a file of
    its own; METAREASON_CACHE_DIR=off keeps nothing."""
    from metareason_ros.core.normalise.normalisers import FootprintGeodesic, RouteStore
    from metareason_ros.core.world.robot import Robot

    monkeypatch.setenv("METAREASON_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(RouteStore, "_loaded", set())
    problems = []
    for k in range(3):
        occ = np.zeros((40, 40), bool)
        occ[:, 20] = True
        occ[5 + 10 * k:12 + 10 * k, 20] = False
        problems.append((Workspace(occ, 1.0), (4.0, 20.0, 0.0), (36.0, 20.0, 0.0)))
    closed = np.zeros((40, 40), bool)
    closed[:, 20] = True  # no route: stored as such
    problems.append((Workspace(closed, 1.0), (4.0, 20.0, 0.0), (36.0, 20.0, 0.0)))
    FootprintGeodesic.forget()
    first = FootprintGeodesic(Robot.circle(1.0))
    assert first.fill(problems, workers=1) == 4
    lengths = [first.length(*p) for p in problems]
    assert math.isinf(lengths[-1]) and all(math.isfinite(v) for v in lengths[:-1])
    (path,) = (tmp_path / "footprint_routes").iterdir()
    assert len(path.read_text().splitlines()) == 4
    with open(path, "a") as f:
        f.write('{"settings": [[1.0, 2.0')  # a write cut short

    FootprintGeodesic.forget()  # the next command: nothing in memory
    monkeypatch.setattr(RouteStore, "_loaded", set())
    again = FootprintGeodesic(Robot.circle(1.0))
    assert again.fill(problems, workers=1) == 0
    assert [again.length(*p) for p in problems] == lengths and again._cache is None
    assert FootprintGeodesic(Robot.circle(1.5)).fill(problems[:1], workers=1) == 1
    assert len(list((tmp_path / "footprint_routes").iterdir())) == 2

    monkeypatch.setenv("METAREASON_CACHE_DIR", "off")
    FootprintGeodesic.forget()
    assert FootprintGeodesic(Robot.circle(1.0)).fill(problems, workers=1) == 4
