"""Workspace distributions: seeded determinism, valid and connected start/goal, clear errors."""
import numpy as np
import pytest

from metareason_ros.offline.generation import distributions as D
from metareason_ros.core.world.collision import exact_collides
from metareason_ros.core.world.robot import Robot

ALL = sorted(D.DISTRIBUTIONS)


def _same(a, b):
    return (np.array_equal(a.workspace.occupied, b.workspace.occupied)
            and a.start == b.start and a.goal == b.goal)


@pytest.mark.parametrize("name", ALL)
def test_seed_fixes_the_problem_and_poses_are_free_and_connected(name):
    robot = Robot.l_shape()
    first = [D.sample(name, s) for s in (0, 1)]
    again = D.sample(name, 0)
    assert _same(first[0], again), "same seed must give the same problem"
    for p in first:
        ws = p.workspace
        assert ws.occupied.shape == (D.SIZE, D.SIZE)
        for pose in (p.start, p.goal):
            assert not exact_collides(ws, robot, *pose), f"{name}: pose {pose} in collision"
        reach = D.Reachability(ws, robot)
        ls, lg = reach.label_of(p.start), reach.label_of(p.goal)
        assert ls > 0 and ls == lg, f"{name}: start and goal not in one certainly-free component"
    if name not in D.PREDICTOR_DISTRIBUTIONS:  # predictor maps keep start/goal fixed
        assert not _same(first[0], first[1]), "different seeds should differ"
    else:
        assert not np.array_equal(first[0].workspace.occupied, first[1].workspace.occupied)


def test_unknown_name_is_named_in_the_error():
    with pytest.raises(D.DistributionError, match="no_such_env"):
        D.sample("no_such_env", 0)


def test_map_distribution_on_a_user_map(tmp_path):
    from PIL import Image

    img = np.full((120, 160), 254, dtype=np.uint8)  # free, 0.5 m cells: 80 x 60 m
    img[:, 78:82] = 0  # a wall with a gap
    img[50:70, 78:82] = 254
    Image.fromarray(img).save(tmp_path / "m.pgm")
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\n"
                                     "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    robot = Robot.l_shape(scale=0.1)
    path = str(tmp_path / "m.yaml")
    a = D.map_problem(path, 3, robot=robot)
    b = D.map_problem(path, 3, robot=robot)
    assert a.start == b.start and a.goal == b.goal
    for pose in (a.start, a.goal):
        assert not exact_collides(a.workspace, robot, *pose)
    sep = np.hypot(a.start[0] - a.goal[0], a.start[1] - a.goal[1])
    assert sep >= D.default_min_separation(a.workspace, robot) - 1e-9


def test_map_errors_name_the_problem(tmp_path):
    with pytest.raises(D.DistributionError, match="does not exist"):
        D.sample(f"map:{tmp_path}/missing.yaml", 0)
    from PIL import Image

    Image.fromarray(np.zeros((40, 40), dtype=np.uint8)).save(tmp_path / "full.pgm")  # all occupied
    (tmp_path / "full.yaml").write_text("image: full.pgm\nresolution: 1.0\norigin: [0, 0, 0]\n"
                                        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    with pytest.raises(D.DistributionError, match="no two collision-free poses"):
        D.sample(f"map:{tmp_path}/full.yaml", 0)
