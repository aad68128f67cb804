"""A robot of the user's own: its footprint travels from `generate --footprint` through the
dataset's manifest to the normalisers (training, evaluation, the meta-reasoner), and data or models
of another robot are refused by name."""
import glob
import json
import os

import numpy as np
import pytest

from metareason_ros.offline.generation.datasets import (DatasetError, GenerateSpec, ReferenceSpec,
                                               dataset_robot)
from metareason_ros.core.normalise.named import NormaliserRobotError, load_normaliser
from metareason_ros.core.normalise.normalisers import Geodesic, StraightLine
from metareason_ros.core.world.robot import FootprintError, Robot, same_robot
from metareason_ros.core.world.workspace import Workspace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = [-0.25, -0.2, 0.25, -0.2, 0.25, 0.2, -0.25, 0.2]


def office():
    """10 x 6 m at 5 cm: a wall across the middle with one 0.8 m door near the top."""
    occ = np.zeros((120, 200), bool)
    occ[:, 99:102] = True
    occ[100:116, 99:102] = False
    return Workspace(occ, 0.05)


def test_committed_datasets_keep_their_fingerprint():
    """The spec's dict leaves out an unset footprint: datasets made before it existed resume."""
    manifests = sorted(glob.glob(os.path.join(ROOT, "data", "published", "*", "manifest.json")))
    assert manifests, "the committed datasets are part of the repository"
    for path in manifests:
        with open(path, encoding="utf-8") as f:
            m = json.load(f)
        spec = GenerateSpec.from_dict(m["spec"])
        assert spec.footprint is None and spec.fingerprint() == m["fingerprint"], path


def test_spec_footprint_round_trip_and_errors(tmp_path):
    base = dict(planner="RRTstar", workspaces=2, runs_per_workspace=1, running_time=0.2,
                reference=ReferenceSpec(("RRTstar",), 1, 0.4))
    yaml_path = tmp_path / "m.yaml"
    from PIL import Image

    Image.fromarray(np.full((40, 40), 254, np.uint8)).save(tmp_path / "m.pgm")
    yaml_path.write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
                         "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    fp = np.asarray(SMALL).reshape(-1, 2).tolist()
    spec = GenerateSpec(env=f"map:{yaml_path}", footprint=fp, **base)
    spec.validate()
    again = GenerateSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again.footprint == fp and again.fingerprint() == spec.fingerprint()
    assert spec.fingerprint() != GenerateSpec(env=f"map:{yaml_path}", **base).fingerprint()
    assert same_robot(spec.robot(), Robot.from_flat(SMALL))
    with pytest.raises(DatasetError, match="footprint: the built-in distribution 'forest'"):
        GenerateSpec(env="forest", footprint=fp, **base).validate()
    with pytest.raises(DatasetError, match="footprint:.*edges cross"):
        GenerateSpec(env=f"map:{yaml_path}", footprint=[[0, 0], [2, 2], [2, 0], [0, 1]],
                     **base).validate()


def test_flat_footprint_errors_name_the_field():
    with pytest.raises(FootprintError, match="--footprint: need a flat list of at least 3"):
        Robot.from_flat([0.0, 0.0, 1.0, 0.0, 1.0], "--footprint")
    with pytest.raises(FootprintError, match="footprint: expected numbers"):
        Robot.from_flat(["a", "b", "c", "d", "e", "f"])
    with pytest.raises(FootprintError, match="--footprint: edges cross"):
        Robot.from_flat([0, 0, 2, 2, 2, 0, 0, 1], "--footprint")
    with pytest.raises(FootprintError, match="footprint: the reference point .* inside"):
        Robot.from_flat([0.0, -0.2, 0.5, -0.2, 0.5, 0.2, 0.0, 0.2])  # origin on the rear edge
    r = Robot.from_flat(SMALL)
    assert r.flat() == SMALL and r.inscribed_radius == pytest.approx(0.2)
    # the same polygon from another first vertex is the same robot
    assert same_robot(r, Robot.from_flat(SMALL[2:] + SMALL[:2]))
    assert not same_robot(r, Robot.l_shape())


def test_the_geodesic_uses_the_robots_own_disc():
    ws = office()
    start, goal = (2.0, 1.0, 0.0), (8.0, 1.0, 0.0)
    line = StraightLine().predict(ws, start, goal)
    small = load_normaliser("geodesic", robot=Robot.from_flat(SMALL)).predict(ws, start, goal)
    # the small robot goes through the door (y 5.0-5.8 m): two legs of about hypot(3, 4.4)
    assert small == pytest.approx(2 * np.hypot(3.0, 4.4), rel=0.03) and small > line + 4.0
    assert small == pytest.approx(Geodesic(Robot.from_flat(SMALL)).predict(ws, start, goal))
    # the L shape's 6 m disc finds no route in a 6 m wide map: the straight-line fallback
    assert load_normaliser("geodesic").predict(ws, start, goal) == pytest.approx(line)


def test_a_cnn_of_another_robot_is_refused_and_auto_falls_back(tmp_path):
    from metareason_ros.core.models import ModelLoadError
    from metareason_ros.core.models import load_normaliser as node_load

    models = os.path.join(ROOT, "models")
    small = Robot.from_flat(SMALL)
    assert same_robot(load_normaliser("cnn", models).robot, Robot.l_shape())
    with pytest.raises(NormaliserRobotError, match="learned the optima of the footprint"):
        load_normaliser("cnn", models, robot=small)
    with pytest.raises(ModelLoadError, match="normaliser 'cnn'.*not of this robot's"):
        node_load("cnn", model_dir=models, robot=small)
    loaded = node_load("auto", model_dir=models, robot=small)
    assert loaded.name == "geodesic" and loaded.fallback and "footprint" in loaded.note
    assert loaded.obj.clearance == pytest.approx(0.2)
    assert node_load("auto", model_dir=models).name == "cnn"


def test_datasets_of_two_robots_are_not_mixed(tmp_path):
    from metareason_ros.offline.generation.datasets import common_robot

    class Fake:
        def __init__(self, footprint):
            self.spec = {"spec": {"footprint": footprint}} if footprint else {"spec": {}}

    a, b = Fake(None), Fake(np.asarray(SMALL).reshape(-1, 2).tolist())
    assert same_robot(dataset_robot(a), Robot.l_shape())
    assert same_robot(dataset_robot(b), Robot.from_flat(SMALL))
    assert same_robot(common_robot([b, b], ["x", "y"]), Robot.from_flat(SMALL))
    with pytest.raises(DatasetError, match="y was planned for the footprint"):
        common_robot([a, b], ["x", "y"])
    with pytest.raises(DatasetError, match="different robots"):
        dataset_robot(type("C", (), {"spec": {"parts": [a.spec, b.spec]}})())
