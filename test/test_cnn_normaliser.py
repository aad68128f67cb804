"""The CNN normaliser: it learns (beats the straight line on held-out maps), accepts any map size,
and its files round-trip and fail loudly when damaged."""
import json
import math

import numpy as np
import pytest

from metareason_ros.core.normalise.cnn import (ROUTE_CAP, CNNConfig, CNNNormaliser,
                                               NormaliserFileError, RouteFeatures, _net, encode)
from metareason_ros.offline.training.cnn_training import accuracy, fit, problem_arrays
from metareason_ros.core.normalise.normalisers import Geodesic, StraightLine
from metareason_ros.core.world.workspace import Workspace


def wall_with_gap(rng, n=96):
    """A wall across the map with one gap at a random height, start and goal fixed on either
    side (as in the paper's predictor distributions): the optimum bends through the gap, which
    only the image shows."""
    occ = np.zeros((n, n), bool)
    occ[:, n // 2 - 1:n // 2 + 1] = True
    g = int(rng.integers(4, n - 14))
    occ[g:g + 10, n // 2 - 1:n // 2 + 1] = False
    ws = Workspace(occ, 1.0)
    start, goal = (8.0, n / 2, 0.0), (n - 8.0, n / 2, 0.0)
    return ws, start, goal


@pytest.fixture(scope="module")
def trained():
    import torch

    torch.set_num_threads(1)  # small batches: one thread is as fast and shares the machine
    rng = np.random.default_rng(0)
    problems = [wall_with_gap(rng) for _ in range(140)]
    label = Geodesic(clearance=0.0)
    optimum = np.array([label.predict(*p) for p in problems])
    train, test = problems[:100], problems[100:]
    imgs, scal, base = problem_arrays(train, CNNConfig(mode="direct"))
    net, metrics = fit(imgs, scal, base, optimum[:100],
                       CNNConfig(mode="direct", epochs=25, patience=10, seed=0))
    return CNNNormaliser(net, CNNConfig(mode="direct")), test, optimum[100:], metrics


def test_cnn_beats_the_straight_line_on_held_out_maps(trained):
    model, test, opt, metrics = trained
    cnn = accuracy([model.predict(*p) for p in test], opt)
    straight = accuracy([StraightLine().predict(*p) for p in test], opt)
    assert cnn > straight + 1.0, (cnn, straight, metrics)


@pytest.mark.parametrize("shape", [(17, 23), (180, 300), (600, 450)])
def test_any_map_size_is_accepted(trained, shape):
    model = trained[0]
    occ = np.zeros(shape, bool)
    occ[shape[0] // 3, :] = True
    ws = Workspace(occ, 0.5, origin_x=-3.0, origin_y=2.0)
    xmin, ymin, xmax, ymax = ws.bounds
    start = (xmin + 0.1 * (xmax - xmin), ymin + 0.1 * (ymax - ymin), 0.0)
    goal = (xmin + 0.9 * (xmax - xmin), ymin + 0.9 * (ymax - ymin), 1.0)
    img = encode(ws, start, goal)
    assert img.shape == (3, 64, 64) and img[0].any() and img[1].max() > 0.5
    value = model.predict(ws, start, goal)
    assert math.isfinite(value) and value > 0


def test_file_round_trip_and_damaged_files(trained, tmp_path):
    model, test, _, _ = trained
    stem = str(tmp_path / "cnn")
    model.save(stem, {"seed": 0})
    again = CNNNormaliser.load(stem + ".pt")
    for p in test[:5]:
        assert again.predict(*p) == pytest.approx(model.predict(*p), rel=1e-6)
    # the robot it learned for is in the manifest (files without one: the L shape)
    from metareason_ros.core.world.robot import Robot, same_robot

    assert json.load(open(stem + ".json"))["footprint"] == Robot.l_shape().footprint.tolist()
    assert same_robot(again.robot, Robot.l_shape())
    # truncated weights
    data = open(stem + ".pt", "rb").read()
    open(stem + ".pt", "wb").write(data[: len(data) // 2])
    with pytest.raises(NormaliserFileError, match="cnn.pt"):
        CNNNormaliser.load(stem)
    open(stem + ".pt", "wb").write(data)
    # another format version
    man = json.load(open(stem + ".json"))
    json.dump({**man, "format_version": 99}, open(stem + ".json", "w"))
    with pytest.raises(NormaliserFileError, match="format version 99"):
        CNNNormaliser.load(stem)
    # corrupt manifest, then missing manifest
    open(stem + ".json", "w").write("{not json")
    with pytest.raises(NormaliserFileError, match="corrupt manifest"):
        CNNNormaliser.load(stem)
    (tmp_path / "cnn.json").unlink()
    with pytest.raises(NormaliserFileError, match="missing"):
        CNNNormaliser.load(stem)


def test_route_features_see_a_gap_that_only_the_thin_disc_passes(tmp_path):
    """A 23 m gap in a wall, and a long way round: the inscribed disc (6 m) goes through it,
    1.5 x (9 m) still does, 2 x (12 m) must go round; with the way round closed too, 2 x has no
    route at all (flag 1.0, capped ratio)."""
    from metareason_ros.core.world.robot import Robot

    occ = np.zeros((200, 200), bool)
    occ[:160, 99:101] = True  # a wall from the bottom, open for y > 160 (40 m: the way round)
    occ[78:101, 99:101] = False  # a 23 m gap near the middle
    start, goal = (20.0, 90.0, 0.0), (180.0, 90.0, 0.0)
    config = CNNConfig(mode="hybrid", hidden=16, clearances=(1.5, 2.0))
    features = RouteFeatures(config, Robot.l_shape())
    base, scal = features(Workspace(occ, 1.0), start, goal)
    assert abs(base - 160.0) < 8.0 and len(scal) == config.n_scalars == 6
    assert scal[2] < 0.05 and scal[3] == 0.0  # 9 m disc: through the gap, about as short
    assert 0.3 < scal[4] <= ROUTE_CAP and scal[5] == 0.0  # 12 m disc: round the top, longer
    occ[160:, 99:101] = True  # close the way round
    _, scal = features(Workspace(occ, 1.0), start, goal)
    assert scal[4:] == [ROUTE_CAP, 1.0]
    # a hybrid network with these features round-trips through its files
    model = CNNNormaliser(_net(config.hidden, config.n_scalars), config)
    stem = str(tmp_path / "hybrid")
    model.save(stem)
    again = CNNNormaliser.load(stem)
    assert again.config.clearances == (1.5, 2.0)
    ws = Workspace(occ, 1.0)
    assert again.predict(ws, start, goal) == pytest.approx(model.predict(ws, start, goal), rel=1e-6)
    # predict (convolutions on its helper thread) is the plain forward pass
    import torch

    base, scalars = features(ws, start, goal)
    with torch.no_grad():
        out = float(model.net(torch.from_numpy(encode(ws, start, goal))[None],
                              torch.tensor([scalars], dtype=torch.float32))[0])
    assert model.predict(ws, start, goal) == pytest.approx(base * math.exp(out), rel=1e-6)


def test_a_pickled_cnn_file_with_a_matching_hash_is_refused_and_never_runs(tmp_path):
    """cnn.pt carrying a pickle that would run code, its manifest's weights_sha256 matching the
    file (so the hash check passes): torch.load(weights_only=True) refuses it, the error names
    the file, the payload never runs, and the node's loader refuses it too (auto does not fall
    back past a damaged file)."""
    import torch
    from _payloads import cnn_files

    from metareason_ros.core.normalise.named import load_normaliser
    from metareason_ros.core.models import ModelLoadError, load_normaliser as node_load

    marker = tmp_path / "ran"
    pt = cnn_files(tmp_path, marker)
    with pytest.raises(NormaliserFileError) as ei:
        load_normaliser("cnn", str(tmp_path))
    assert f"{pt}: cannot load the weights" in str(ei.value)
    for name in ("cnn", "auto"):
        with pytest.raises(ModelLoadError, match="cannot load the weights"):
            node_load(name, model_dir=str(tmp_path))
    assert not marker.exists()
    torch.load(pt, weights_only=False)  # the control: an unrestricted load runs it
    assert marker.is_dir()
