"""The learned normaliser: a CNN that predicts a problem's optimal path cost from the map image.

As in the paper: two 5 x 5 convolutions, each followed by 2 x 2 max-pooling, then fully
connected layers, trained with squared loss. Start and goal are input channels (a real map's
start and goal change from request to request). Input: the occupancy resampled to 64 x 64 cells
(max-pooled, so thin walls survive) plus a Gaussian blob at the start and one at the goal; any map
size is accepted.

Two targets (``mode``):
* ``direct``: log(optimum / straight line), the paper's kind of predictor;
* ``hybrid``: log(optimum / geodesic), i.e. the CNN learns the correction to the classical
  geodesic normaliser (turning cost, clearance the disc model misses). The geodesic length is fed
  to the head as a scalar feature too.

Files: ``<name>.pt`` (state dict, loaded with ``torch.load(weights_only=True)``) beside
``<name>.json`` (manifest: format version, mode, input size, hyper-parameters, data, metrics).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass

import numpy as np

from metareason_ros.core.normalise.normalisers import Geodesic, Normaliser, StraightLine
from metareason_ros.core.world.workspace import Workspace
from metareason_ros.core.world.robot import Robot, robot_of
from concurrent.futures import ThreadPoolExecutor

FORMAT_VERSION = 1
INPUT = 64


class NormaliserFileError(ValueError):
    """A normaliser model file that cannot be used; the message names the file and why."""


def occupancy_channel(ws: Workspace, size: int = INPUT) -> np.ndarray:
    """(size, size) float32: the occupancy max-pooled to size x size (thin walls survive)."""
    from metareason_ros.core.normalise._fmm import max_pool  # lazy: pulls numba (~0.25 s)

    occ = ws.occupied
    h, w = occ.shape
    ys = (np.arange(size + 1) * h) // size
    xs = (np.arange(size + 1) * w) // size
    # bin i covers rows [ys[i], ys[i+1]), at least one row (maps smaller than the input repeat)
    y0, y1 = np.maximum(ys[:-1], 0), np.maximum(ys[1:], ys[:-1] + 1)
    x0, x1 = np.maximum(xs[:-1], 0), np.maximum(xs[1:], xs[:-1] + 1)
    y1, x1 = np.minimum(y1, h), np.minimum(x1, w)
    return max_pool(occ, y0, y1, x0, x1)


def encode(ws: Workspace, start, goal, size: int = INPUT,
           occupancy: np.ndarray | None = None) -> np.ndarray:
    """(3, size, size) float32: occupancy (max-pooled; pass ``occupancy`` to reuse a map's),
    start blob, goal blob."""
    img = np.zeros((3, size, size), np.float32)
    img[0] = occupancy_channel(ws, size) if occupancy is None else occupancy
    xmin, ymin, xmax, ymax = ws.bounds
    g = (np.arange(size) + 0.5) / size
    k = 1.0 / (2 * (1.5 / size) ** 2)
    for ch, pose in ((1, start), (2, goal)):
        u = (pose[0] - xmin) / (xmax - xmin)
        v = (pose[1] - ymin) / (ymax - ymin)
        # separable Gaussian: exp(-(dx^2 + dy^2) k) = outer(exp(-dy^2 k), exp(-dx^2 k))
        img[ch] = np.outer(np.exp(-((g - v) ** 2) * k), np.exp(-((g - u) ** 2) * k))
    return img


def _net(hidden: int, n_scalars: int = 2):
    """The paper's CNN. With more than the two base scalars (``CNNConfig.clearances``) it has a
    second part: a small MLP on the scalars alone, trained first (``fit``), and the CNN then
    learns what is left, weighted by ``image_weight`` (a buffer chosen on validation). Trained
    jointly, the few route features were drowned among the 8,192 image features of the head and
    the result varied with the seed (predictor_2 96.4-97.6%); in two stages 98.7-98.8% (same
    data, two seeds)."""
    import torch.nn as nn  # torch: ~0.9 s to import, only where a network runs

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.features = nn.Sequential(
                nn.Conv2d(3, 16, 5, padding=2), nn.ReLU(), nn.MaxPool2d(2),
                nn.Conv2d(16, 32, 5, padding=2), nn.ReLU(), nn.MaxPool2d(2))
            self.head = nn.Sequential(nn.Linear(32 * (INPUT // 4) ** 2 + n_scalars, hidden),
                                      nn.ReLU(), nn.Linear(hidden, 1))
            self.scalar_head = None
            if n_scalars > 2:
                import torch  # torch: ~0.9 s to import, only where a network runs

                self.scalar_head = nn.Sequential(nn.Linear(n_scalars, 32), nn.ReLU(),
                                                 nn.Linear(32, 1))
                self.register_buffer("image_weight", torch.ones(()))

        def image_part(self, img, scalars, z=None):
            import torch  # torch: ~0.9 s to import, only where a network runs

            z = self.features(img).flatten(1) if z is None else z
            return self.head(torch.cat([z, scalars], 1)).squeeze(1)

        def forward(self, img, scalars, z=None):
            """``z``: the convolutional features of ``img``, if already computed."""
            out = self.image_part(img, scalars, z)
            if self.scalar_head is not None:
                out = self.scalar_head(scalars).squeeze(1) + self.image_weight * out
            return out

    return Net()


@dataclass
class CNNConfig:
    mode: str = "hybrid"  # or "direct"
    hidden: int = 128
    lr: float = 1e-3
    batch: int = 32
    epochs: int = 150
    patience: int = 20
    seed: int = 0
    # hybrid only: extra geodesic lengths for discs of these multiples of the robot's inscribed
    # radius, as features. Where a wider disc has to go round, the short route runs through a
    # gap the robot fits only at some headings, which the sampling planners often miss: the
    # reference optimum is then the long way (on predictor_2, 96.6% for the geodesic alone,
    # 99.2% for a small MLP on these features, in a study on the committed data). () is the
    # original two-scalar network.
    clearances: tuple = ()

    @property
    def n_scalars(self) -> int:
        return 2 + 2 * len(self.clearances)


#: the clearances of newly trained hybrid CNNs (see ``CNNConfig.clearances``)
DEFAULT_CLEARANCES = (1.5, 2.0)
# a route feature log(wide / base) is capped here: "much longer or no route" is one answer
ROUTE_CAP = 0.5


class RouteFeatures:
    """The CNN's scalar inputs for a problem: (base length, scalars), per map cached.

    base: the geodesic of the inscribed disc (hybrid) or the straight line (direct); scalars:
    log(base / straight), base / 1000, then per extra clearance log(length / base) (capped at
    ``ROUTE_CAP``) and 1.0 where that disc has no route at all."""

    def __init__(self, config: "CNNConfig", robot=None):
        robot = robot or Robot.l_shape()
        self.hybrid = config.mode == "hybrid"
        self.geodesic = Geodesic(robot)
        self.wide = [Geodesic(robot, clearance=k * robot.inscribed_radius)
                     for k in (config.clearances if self.hybrid else ())]

    def prepare(self, workspace) -> None:
        self.prepare_base(workspace)
        self.prepare_wide(workspace)

    def prepare_base(self, workspace) -> None:
        if self.hybrid:
            self.geodesic.prepare(workspace)

    def prepare_wide(self, workspace) -> None:
        for g in self.wide:
            g.prepare(workspace)

    def __call__(self, ws, start, goal) -> tuple[float, list]:
        straight = max(StraightLine().predict(ws, start, goal), 1e-6)
        base = max(self.geodesic.predict(ws, start, goal), 1e-6) if self.hybrid else straight
        scal = [math.log(base / straight), base / 1000.0]
        for g in self.wide:
            length = g.length(ws, start, goal)
            scal += ([min(math.log(max(length, 1e-6) / base), ROUTE_CAP), 0.0]
                     if math.isfinite(length) else [ROUTE_CAP, 1.0])
        return base, scal


class CNNNormaliser(Normaliser):
    """A trained CNN normaliser (see the module docstring)."""

    def __init__(self, net, config: CNNConfig, manifest: dict | None = None, robot=None):
        self.net = net.eval()
        self.config = config
        self.manifest = manifest or {}
        self.name = f"cnn_{config.mode}"
        self.oof = dict(self.manifest.get("out_of_fold", {}))
        # the robot it learned for: its route features are discs of that robot's radius, and
        # its optima are that robot's (files without "footprint": the L shape)
        self.robot = robot or robot_of(self.manifest.get("footprint"))
        self._features = RouteFeatures(config, self.robot)
        self._occupancy: tuple | None = None  # (fingerprint, occupancy channel): once per map
        self._pool = None  # one helper thread for the convolutions (``predict``)
        # a lower bound the prediction never goes below (``load_normaliser`` sets the
        # footprint geodesic): the net cannot know that a gap is closed at every heading
        self.floor = None

    def prepare(self, workspace) -> None:
        wide = self._helper().submit(self._features.prepare_wide, workspace)  # beside the rest
        try:
            self._features.prepare_base(workspace)
            self._occupancy_of(workspace)
            if self.floor is not None:
                self.floor.prepare(workspace)
        finally:
            wide.result()

    def predict(self, workspace, start, goal) -> float:
        """The net's prediction (``predict_net``), raised to ``floor``'s where that is
        higher."""
        v = self.predict_net(workspace, start, goal)
        if self.floor is not None:
            v = max(v, float(self.floor.predict(workspace, start, goal)))
        return v

    def _occupancy_of(self, workspace) -> np.ndarray:
        key = workspace.fingerprint()
        if self._occupancy is None or self._occupancy[0] != key:
            self._occupancy = (key, occupancy_channel(workspace))
        return self._occupancy[1]

    def predict_net(self, workspace, start, goal) -> float:
        """The network's predicted optimum; on a problem the network was trained on, the out-of-fold
        prediction of a network that was not (``out_of_fold``), so training sees honest q."""
        if self.oof:
            v = self.oof.get(problem_key(workspace, start, goal))
            if v is not None:
                return float(v)
        import torch  # torch: ~0.9 s to import, only where a network runs

        occupancy = self._occupancy_of(workspace)
        # the convolutions need only the image: they run on a helper thread while this one
        # marches the geodesics (both release the GIL), about 6 ms off a request
        conv = self._helper().submit(self._conv_features, workspace, start, goal, occupancy)
        try:
            base, scalars = self._features(workspace, start, goal)
        finally:
            img, z = conv.result()
        scal = torch.tensor([scalars], dtype=torch.float32)
        with torch.no_grad():
            out = float(self.net(img, scal, z)[0])
        return float(base * math.exp(out))

    def _helper(self):
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cnn")
        return self._pool

    def _conv_features(self, workspace, start, goal, occupancy):
        import torch  # torch: ~0.9 s to import, only where a network runs

        img = torch.from_numpy(encode(workspace, start, goal, occupancy=occupancy))[None]
        with torch.no_grad():
            return img, self.net.features(img).flatten(1)

    def save(self, path_stem: str, extra: dict | None = None) -> str:
        import torch  # torch: ~0.9 s to import, only where a network runs

        os.makedirs(os.path.dirname(os.path.abspath(path_stem)), exist_ok=True)
        weights = path_stem + ".pt"
        torch.save(self.net.state_dict(), weights)
        with open(weights, "rb") as f:
            digest = hashlib.sha256(f.read()).hexdigest()
        manifest = {"format_version": FORMAT_VERSION, "method": "cnn", "mode": self.config.mode,
                    "input": [3, INPUT, INPUT], "config": asdict(self.config),
                    "weights_sha256": digest, **self.manifest, **(extra or {}),
                    "footprint": self.robot.footprint.tolist(), "out_of_fold": self.oof}
        with open(path_stem + ".json", "w", encoding="utf-8") as f:
            json.dump(manifest, f, indent=2, default=str)
        return path_stem + ".json"

    @classmethod
    def load(cls, path: str) -> "CNNNormaliser":
        """Load ``stem.json`` + ``stem.pt``; errors name the file and the problem."""
        import torch  # torch: ~0.9 s to import, only where a network runs

        stem = path[:-5] if path.endswith(".json") else path[:-3] if path.endswith(".pt") else path
        mpath, wpath = stem + ".json", stem + ".pt"
        for p in (mpath, wpath):
            if not os.path.isfile(p):
                raise NormaliserFileError(f"{p}: missing (the CNN normaliser needs both "
                                          f"{os.path.basename(mpath)} and "
                                          f"{os.path.basename(wpath)})")
        try:
            with open(mpath, encoding="utf-8") as f:
                manifest = json.load(f)
        except json.JSONDecodeError as exc:
            raise NormaliserFileError(f"{mpath}: corrupt manifest ({exc})") from exc
        if manifest.get("format_version") != FORMAT_VERSION:
            raise NormaliserFileError(f"{mpath}: format version "
                                      f"{manifest.get('format_version')!r}; this package reads "
                                      f"{FORMAT_VERSION}")
        if manifest.get("method") != "cnn":
            raise NormaliserFileError(f"{mpath}: method {manifest.get('method')!r} is not cnn")
        with open(wpath, "rb") as f:
            data = f.read()
        if hashlib.sha256(data).hexdigest() != manifest.get("weights_sha256"):
            raise NormaliserFileError(f"{wpath}: does not match its manifest (truncated or "
                                      "replaced)")
        try:
            config = CNNConfig(**manifest["config"])
            config.clearances = tuple(float(c) for c in config.clearances)
        except (KeyError, TypeError, ValueError) as exc:
            raise NormaliserFileError(f"{mpath}: bad 'config' ({exc})") from exc
        net = _net(config.hidden, config.n_scalars)
        try:
            state = torch.load(wpath, weights_only=True, map_location="cpu")
            net.load_state_dict(state)
        except Exception as exc:  # noqa: BLE001 - torch raises many kinds
            raise NormaliserFileError(f"{wpath}: cannot load the weights ({exc})") from exc

        try:
            robot = robot_of(manifest.get("footprint"))
        except (TypeError, ValueError) as exc:
            raise NormaliserFileError(f"{mpath}: bad 'footprint' ({exc})") from exc
        return cls(net, config, manifest, robot)


def problem_key(ws: Workspace, start, goal) -> str:
    """A problem's identity by content (map, start, goal)."""
    return (f"{ws.fingerprint()}|{np.round(np.asarray(start, float), 6).tolist()}|"
            f"{np.round(np.asarray(goal, float), 6).tolist()}")
