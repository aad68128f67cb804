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
import time
from dataclasses import asdict, dataclass

import numpy as np

from ..data.datasets import is_held_out
from ..modelfiles import manifest_path
from .normalisers import Geodesic, Normaliser, StraightLine
from ..world.workspace import Workspace

FORMAT_VERSION = 1
INPUT = 64


class NormaliserFileError(ValueError):
    """A normaliser model file that cannot be used; the message names the file and why."""


def occupancy_channel(ws: Workspace, size: int = INPUT) -> np.ndarray:
    """(size, size) float32: the occupancy max-pooled to size x size (thin walls survive)."""
    from ._fmm import max_pool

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
    import torch.nn as nn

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
                import torch

                self.scalar_head = nn.Sequential(nn.Linear(n_scalars, 32), nn.ReLU(),
                                                 nn.Linear(32, 1))
                self.register_buffer("image_weight", torch.ones(()))

        def image_part(self, img, scalars, z=None):
            import torch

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
        from ..world.robot import Robot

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
        from ..world.robot import robot_of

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
        import torch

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
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cnn")
        return self._pool

    def _conv_features(self, workspace, start, goal, occupancy):
        import torch

        img = torch.from_numpy(encode(workspace, start, goal, occupancy=occupancy))[None]
        with torch.no_grad():
            return img, self.net.features(img).flatten(1)

    def save(self, path_stem: str, extra: dict | None = None) -> str:
        import torch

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
        import torch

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
        from ..world.robot import robot_of

        try:
            robot = robot_of(manifest.get("footprint"))
        except (TypeError, ValueError) as exc:
            raise NormaliserFileError(f"{mpath}: bad 'footprint' ({exc})") from exc
        return cls(net, config, manifest, robot)


# ----------------------------------------------------------------------------- training
def problem_arrays(problems, config: "CNNConfig", robot=None):
    """Encoded images, scalar features and base lengths for (workspace, start, goal) triples."""
    features = RouteFeatures(config, robot)
    imgs, scal, base = [], [], []
    for ws, start, goal in problems:
        b, s = features(ws, start, goal)
        imgs.append(encode(ws, start, goal))
        scal.append(s)
        base.append(b)
    return (np.stack(imgs), np.asarray(scal, np.float32), np.asarray(base, float))


def fit(imgs, scal, base, optimum, config: CNNConfig, val_fraction: float = 0.2,
        progress: bool = False):
    """Train on log(optimum / base) with squared loss; early stopping on a validation split."""
    import torch

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    n = len(optimum)
    idx = rng.permutation(n)
    n_val = max(1, int(round(val_fraction * n)))
    va, tr = idx[:n_val], idx[n_val:]
    y = np.log(np.asarray(optimum) / base).astype(np.float32)
    X, S, Y = torch.from_numpy(imgs), torch.from_numpy(scal), torch.from_numpy(y)
    net = _net(config.hidden, config.n_scalars)
    if net.scalar_head is not None:  # stage 1: the route features alone; then frozen
        _fit_scalar_head(net.scalar_head, S, Y, tr, va)
        for p in net.scalar_head.parameters():
            p.requires_grad_(False)
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=config.lr,
                           weight_decay=1e-5)
    best, best_state, bad = math.inf, None, 0
    from ..progress import progress as make_progress

    bar = make_progress(config.epochs, f"cnn ({config.mode})", "epoch", progress)
    t0 = time.monotonic()
    for _ in range(config.epochs):
        if bar is not None:
            bar.update(1)
        net.train()
        perm = tr[rng.permutation(len(tr))]
        for b in range(0, len(perm), config.batch):
            j = torch.from_numpy(perm[b:b + config.batch])
            opt.zero_grad()
            loss = torch.mean((net(X[j], S[j]) - Y[j]) ** 2)
            loss.backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            val = float(torch.mean((net(X[va], S[va]) - Y[va]) ** 2))
        if val < best - 1e-7:
            best, bad = val, 0
            best_state = {k: v.clone() for k, v in net.state_dict().items()}
        else:
            bad += 1
            if bad >= config.patience:
                break
    if bar is not None:
        bar.set_postfix(val_mse=f"{best:.4g}")
        bar.close()
    if best_state is None:
        raise ValueError(f"cnn ({config.mode}): the validation loss was never finite (lr "
                         f"{config.lr}); check the labels (optimum > 0) or lower the learning rate")
    net.load_state_dict(best_state)
    if net.scalar_head is not None:  # how much of the image part to trust, on validation
        with torch.no_grad():
            s_va = net.scalar_head(S[va]).squeeze(1).numpy()
            i_va = net.image_part(X[va], S[va]).numpy()
        scores = [(accuracy(base[va] * np.exp(s_va + a * i_va), np.asarray(optimum)[va]), -a)
                  for a in IMAGE_WEIGHTS]
        net.image_weight.fill_(-max(scores)[1])
    with torch.no_grad():
        pred = base[va] * np.exp(net(X[va], S[va]).numpy())
    acc = accuracy(pred, np.asarray(optimum)[va])
    metrics = {"val_mse_log": best, "val_accuracy": acc, "n_train": int(len(tr)),
               "n_val": int(n_val), "train_s": round(time.monotonic() - t0, 1)}
    if net.scalar_head is not None:
        metrics["image_weight"] = float(net.image_weight)
    return net.eval(), metrics


#: the candidate weights of the CNN's image part after the route-feature stage (ties: smaller)
IMAGE_WEIGHTS = (0.0, 0.25, 0.5, 0.75, 1.0)


def _fit_scalar_head(mlp, S, Y, tr, va, steps: int = 3000, patience: int = 200):
    """Stage 1 of ``fit``: full-batch Adam on the squared log error, early-stopped on ``va``."""
    import torch

    opt = torch.optim.Adam(mlp.parameters(), lr=3e-3, weight_decay=1e-4)
    best, best_state, bad = math.inf, None, 0
    for _ in range(steps):
        opt.zero_grad()
        loss = torch.mean((mlp(S[tr]).squeeze(1) - Y[tr]) ** 2)
        loss.backward()
        opt.step()
        with torch.no_grad():
            val = float(torch.mean((mlp(S[va]).squeeze(1) - Y[va]) ** 2))
        if val < best - 1e-9:
            best, bad = val, 0
            best_state = {k: v.clone() for k, v in mlp.state_dict().items()}
        else:
            bad += 1
            if bad >= patience:
                break
    if best_state is not None:
        mlp.load_state_dict(best_state)


def accuracy(predicted, optimal) -> float:
    """The paper's accuracy: 100 x (1 - mean |predicted - optimal| / optimal)."""
    predicted, optimal = np.asarray(predicted, float), np.asarray(optimal, float)
    return float(100.0 * (1.0 - np.mean(np.abs(predicted - optimal) / optimal)))


def cross_validate(imgs, scal, base, optimum, grid: list, folds: int = 3, seed: int = 0):
    """Mean validation accuracy per config of ``grid`` over ``folds`` splits; the best config."""
    results = []
    for cfg in grid:
        accs = []
        for k in range(folds):
            c = CNNConfig(**{**asdict(cfg), "seed": seed + k})
            _, m = fit(imgs, scal, base, optimum, c, val_fraction=1.0 / folds)
            accs.append(m["val_accuracy"])
        results.append((float(np.mean(accs)), cfg))
    results.sort(key=lambda r: -r[0])
    return results[0][1], [(a, asdict(c)) for a, c in results]


def workspace_problems(datasets):
    """Unique (workspace, start, goal, optimum, distribution, workspace key) of datasets."""
    out = []
    for d_index, ds in enumerate(datasets):
        for wid, w in sorted(ds.workspaces.items()):
            if not np.isfinite(w["best_known_optimum"]):
                continue
            out.append((ds.workspace(wid), tuple(w["start"]), tuple(w["goal"]),
                        float(w["best_known_optimum"]), w["distribution"], (d_index, wid)))
    return out


def split_problems(problems, held_out_fraction: float = 0.2):
    """(train, held-out) by ``datasets.is_held_out`` (deterministic, independent of order)."""
    test = [is_held_out(*p[:3], fraction=held_out_fraction) for p in problems]
    return ([p for p, t in zip(problems, test) if not t], [p for p, t in zip(problems, test) if t])


def problem_key(ws: Workspace, start, goal) -> str:
    """A problem's identity by content (map, start, goal)."""
    return (f"{ws.fingerprint()}|{np.round(np.asarray(start, float), 6).tolist()}|"
            f"{np.round(np.asarray(goal, float), 6).tolist()}")


def out_of_fold(imgs, scal, base, optimum, problems, config: CNNConfig, folds: int = 2) -> dict:
    """problem key -> the prediction of a CNN that did not see that problem (k-fold by problem).

    The policies learn from q as the CNN makes it; on the CNN's own training problems its
    prediction is near the label, which holds the runs' final costs, i.e. their future. Policies
    are trained with these out-of-fold predictions instead (``CNNNormaliser.predict``)."""
    import torch

    keys = [problem_key(*p) for p in problems]
    fold = np.array([int(hashlib.sha256(("oof" + k).encode()).hexdigest()[:8], 16) % folds
                     for k in keys])
    out = {}
    for k in range(folds):
        tr, te = np.flatnonzero(fold != k), np.flatnonzero(fold == k)
        if len(tr) < 4 or not len(te):
            continue
        net, _ = fit(imgs[tr], scal[tr], base[tr], np.asarray(optimum)[tr], config)
        with torch.no_grad():
            z = net(torch.from_numpy(imgs[te]), torch.from_numpy(scal[te])).numpy()
        for i, v in zip(te, base[te] * np.exp(z)):
            out[keys[i]] = float(v)
    return out


DEFAULT_GRID = (CNNConfig(lr=1e-3, hidden=128, batch=32), CNNConfig(lr=3e-4, hidden=128, batch=16),
                CNNConfig(lr=1e-3, hidden=64, batch=16))


def train_from_datasets(data_dirs, out_stem: str, mode: str = "hybrid", seed: int = 0,
                        clearances: tuple = DEFAULT_CLEARANCES,
                        folds: int = 3, epochs: int = 150, grid=DEFAULT_GRID,
                        progress: bool = True, extra: dict | None = None,
                        oof_folds: int = 2) -> dict:
    """Cross-validate the grid on the training workspaces, train the best config, save.

    Held-out workspaces (``held_out``) are never seen; their accuracy is in the manifest.
    """
    from dataclasses import replace

    from ..data.datasets import common_robot, load_dataset

    datasets = [load_dataset(d) for d in data_dirs]
    robot = common_robot(datasets, data_dirs)
    problems = workspace_problems(datasets)
    train, test = split_problems(problems)
    if len(train) < 10:
        raise ValueError(f"--data: only {len(train)} training workspaces with a reference "
                         "optimum; the CNN needs at least 10")
    clearances = tuple(clearances) if mode == "hybrid" else ()
    grid = [replace(c, mode=mode, epochs=epochs, seed=seed, clearances=clearances) for c in grid]
    imgs, scal, base = problem_arrays([p[:3] for p in train], grid[0], robot)
    y = np.array([p[3] for p in train])
    if len(grid) > 1 and folds > 1:
        best, cv = cross_validate(imgs, scal, base, y, grid, folds=folds, seed=seed)
    else:
        best, cv = grid[0], []
    net, metrics = fit(imgs, scal, base, y, best, progress=progress)
    model = CNNNormaliser(net, best, robot=robot)
    if oof_folds > 1:
        model.oof = out_of_fold(imgs, scal, base, y, [p[:3] for p in train], best, oof_folds)
    metrics.update(cv=cv, n_held_out=len(test))
    if test:
        held = np.array([model.predict(*p[:3]) for p in test])
        opt = np.array([p[3] for p in test])
        metrics["held_out_accuracy"] = accuracy(held, opt)
        per = {}
        for dist in sorted({p[4] for p in test}):
            m = np.array([p[4] == dist for p in test])
            per[dist] = accuracy(held[m], opt[m])
        metrics["held_out_accuracy_per_distribution"] = per
    spec = [{"dir": manifest_path(d), "fingerprint": ds.spec.get("fingerprint"),
             "env": ds.spec.get("spec", {}).get("env"), "workspaces": int(len(ds.workspaces))}
            for d, ds in zip(data_dirs, datasets)]
    model.save(out_stem, {"training_data": spec, "split": "sha256 of (map, start, goal) < 0.2 "
                          "is held out (datasets.is_held_out)", "metrics": metrics,
                          "seed": seed, **(extra or {})})
    return metrics
