"""Training the CNN normaliser on datasets' reference optima (offline; inference is
core/normalise/cnn.py): problem arrays, the fit with early stopping, cross-validation over a
small grid, out-of-fold labels for the policies, and ``train_from_datasets``.
"""
from __future__ import annotations

import hashlib
import math
import time
from dataclasses import asdict
from dataclasses import replace

import numpy as np

from metareason_ros.core.modelfiles import manifest_path
from metareason_ros.core.normalise.cnn import (DEFAULT_CLEARANCES, CNNConfig, CNNNormaliser,
                                               RouteFeatures, _net, encode, problem_key)
from metareason_ros.offline.generation.datasets import is_held_out
from metareason_ros.core.progress import progress as make_progress
from metareason_ros.offline.generation.datasets import common_robot, load_dataset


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
    import torch  # torch: ~0.9 s to import, only where a network runs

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
    import torch  # torch: ~0.9 s to import, only where a network runs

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


def out_of_fold(imgs, scal, base, optimum, problems, config: CNNConfig, folds: int = 2) -> dict:
    """problem key -> the prediction of a CNN that did not see that problem (k-fold by problem).

    The policies learn from q as the CNN makes it; on the CNN's own training problems its
    prediction is near the label, which holds the runs' final costs, i.e. their future. Policies
    are trained with these out-of-fold predictions instead (``CNNNormaliser.predict``)."""
    import torch  # torch: ~0.9 s to import, only where a network runs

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
