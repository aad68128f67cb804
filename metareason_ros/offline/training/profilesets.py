"""Profiles as the policies' training and evaluation code sees them.

:class:`ProfileSet` holds raw best costs (N, T + 1) with, per profile, the workspace's reference
optimum (``optimum``: what every utility is scored with) and the optimum the policy is told
(``predicted``: the normaliser's prediction; ground truth only in the normaliser study). Only
complete profiles are kept (a failed run has no profile to stop on).

``from_dataset`` adapts the project's :class:`~metareason_ros.offline.generation.datasets.ProfileDataset`;
``load_profiles(dir)`` is the one line that reads a dataset directory (it falls back to the
``.npz`` layout of the throw-away datasets made before ``datasets.py`` existed).
"""
from __future__ import annotations

import glob
import os
from dataclasses import dataclass, field

import numpy as np

from metareason_ros.core.modelfiles import manifest_path
from metareason_ros.core.planning.profile import normalised_time, oracle_stop, quality, utility
from metareason_ros.core.policies.base import EpisodeContext
from metareason_ros.core.modelfiles import data_hash
from metareason_ros.offline.generation.datasets import (ProfileDataset, dataset_robot, is_held_out,
                                                        load_dataset)
from metareason_ros.core.normalise.named import load_normaliser
from metareason_ros.core.normalise.normalisers import fill_routes


@dataclass
class ProfileSet:
    costs: np.ndarray  # (N, T + 1) raw best cost per decision step
    optimum: np.ndarray  # (N,) reference optimum (scoring)
    predicted: np.ndarray  # (N,) the optimum the policy is told
    workspace_id: np.ndarray  # (N,) int64
    planner: str = ""
    levels: int = 30
    running_time: float = 2.0
    spec: dict = field(default_factory=dict)
    distribution: np.ndarray | None = None
    held_out: np.ndarray | None = None  # (N,) bool: the project-wide held-out workspaces

    def __post_init__(self):
        self.costs = np.asarray(self.costs, dtype=float)
        n = len(self.costs)
        self.optimum = np.broadcast_to(np.asarray(self.optimum, dtype=float), (n,)).copy()
        self.predicted = np.broadcast_to(np.asarray(self.predicted, dtype=float), (n,)).copy()
        self.workspace_id = np.asarray(self.workspace_id, dtype=np.int64).reshape(n)
        self._cache = {}

    # -- sizes
    def __len__(self) -> int:
        return len(self.costs)

    @property
    def steps(self) -> int:
        return self.costs.shape[1] - 1

    @property
    def first_cost(self) -> np.ndarray:
        return self.costs[:, 0]

    @property
    def t(self) -> np.ndarray:
        return normalised_time(self.steps)

    # -- quality: what is scored and what the policy sees
    def _levels(self, opt) -> np.ndarray:
        q = quality(self.costs, self.first_cost, opt, self.levels)
        lv = np.rint(q * self.levels).astype(np.int64)
        return np.maximum.accumulate(lv, axis=1)

    @property
    def q_true(self) -> np.ndarray:
        if "qt" not in self._cache:
            self._cache["qt"] = self._levels(self.optimum) / self.levels
        return self._cache["qt"]

    @property
    def levels_seen(self) -> np.ndarray:
        if "ls" not in self._cache:
            self._cache["ls"] = self._levels(self.predicted)
        return self._cache["ls"]

    @property
    def q_seen(self) -> np.ndarray:
        return self.levels_seen / self.levels

    def utilities(self, w: float) -> np.ndarray:
        """True utility of stopping at each step, (N, T + 1)."""
        return utility(self.q_true, self.t, w)

    def oracle_steps(self, w: float) -> np.ndarray:
        return oracle_stop(self.q_true, w)

    def contexts(self, w: float) -> list:
        return [EpisodeContext(w=float(w), predicted_optimum=float(p), first_cost=float(c),
                               steps=self.steps, levels=self.levels,
                               running_time=self.running_time)
                for p, c in zip(self.predicted, self.first_cost)]

    def gain_ratio(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            r = (self.first_cost - self.predicted) / self.first_cost
        return np.clip(np.nan_to_num(r, nan=0.0), 0.0, 1.0)

    # -- subsets and splits
    def subset(self, mask) -> "ProfileSet":
        idx = np.flatnonzero(mask) if np.asarray(mask).dtype == bool else np.asarray(mask)
        return ProfileSet(self.costs[idx], self.optimum[idx], self.predicted[idx],
                          self.workspace_id[idx], self.planner, self.levels, self.running_time,
                          dict(self.spec),
                          None if self.distribution is None else self.distribution[idx],
                          None if self.held_out is None else self.held_out[idx])

    def split_by_workspace(self, fraction: float, seed: int = 0):
        """(first, second): ``fraction`` of the workspaces in the second; none in both."""
        ws = np.unique(self.workspace_id)
        rng = np.random.default_rng(seed)
        rng.shuffle(ws)
        n_second = int(round(fraction * len(ws)))
        if len(ws) >= 2:
            n_second = min(max(n_second, 1), len(ws) - 1)
        second = np.isin(self.workspace_id, ws[:n_second])
        return self.subset(~second), self.subset(second)

    def workspace_folds(self, k: int, seed: int = 0) -> list:
        """k (fit, val) pairs: the workspaces dealt into k folds, each fold the validation set
        once (cross-validation that never splits a workspace)."""
        ws = np.unique(self.workspace_id)
        np.random.default_rng(seed).shuffle(ws)
        out = []
        for fold in np.array_split(ws, k):
            m = np.isin(self.workspace_id, fold)
            out.append((self.subset(~m), self.subset(m)))
        return out

    def with_predicted(self, predicted) -> "ProfileSet":
        out = self.subset(np.arange(len(self)))
        out.predicted = np.broadcast_to(np.asarray(predicted, dtype=float), (len(self),)).copy()
        return out

    def hash(self) -> str:
        return data_hash(self.costs, self.optimum, self.predicted, self.workspace_id)

    def describe(self) -> dict:
        return {"profiles": len(self), "workspaces": int(len(np.unique(self.workspace_id))),
                "steps": self.steps, "levels": self.levels, "planner": self.planner,
                "running_time": self.running_time, "hash": self.hash(),
                "spec": self.spec}


def from_dataset(ds, predicted=None, planner: str | None = None, levels: int = 30) -> ProfileSet:
    """A ProfileSet from the project's ProfileDataset (datasets.load_dataset), complete runs only.

    ``predicted`` (N,) is the normaliser's optimum per run; None uses the reference optimum
    (``ds.optimum``): the ground-truth normaliser, until the learned one lands.
    ``planner`` keeps only that planner's runs (a dataset may hold several).
    """
    costs = np.asarray(ds.costs, dtype=float)
    ok = np.asarray(ds.ok, dtype=bool) & np.all(np.isfinite(costs), axis=1)
    opt = np.asarray(ds.optimum, dtype=float)
    ok &= np.isfinite(opt)
    pred = opt if predicted is None else np.asarray(predicted, dtype=float)
    ok &= np.isfinite(pred)
    planners = np.asarray(ds.planner).astype(str)
    if planner is not None:
        ok &= planners == planner
    names = sorted(set(planners[ok].tolist()))
    if len(names) > 1:
        raise ValueError(f"dataset holds several planners ({', '.join(names)}): pick one with "
                         "--planner")
    spec = dict(getattr(ds, "spec", {}) or {})
    dist = getattr(ds, "distribution", None)
    return ProfileSet(costs[ok], opt[ok], pred[ok], np.asarray(ds.workspace_id)[ok],
                      names[0] if names else (planner or ""), levels,
                      float(getattr(ds, "running_time", 2.0) or 2.0), spec,
                      None if dist is None else np.asarray(dist).astype(str)[ok])


class _NpzDataset:
    """The throw-away layout used before datasets.py: one .npz of arrays per planner."""

    def __init__(self, paths):
        parts = [dict(np.load(p, allow_pickle=False)) for p in paths]
        cat = {k: np.concatenate([np.atleast_1d(p[k]) for p in parts])
               for k in ("costs", "times", "ok", "workspace_id", "optimum", "planner",
                         "distribution")}
        self.__dict__.update(cat)
        self.steps = int(parts[0]["steps"])
        self.running_time = float(parts[0]["running_time"])
        self.spec = {"source": [os.path.basename(p) for p in paths]}


def load_dataset_any(path):
    """The project's dataset reader (datasets.load_dataset); the throw-away .npz layout (a file,
    or a directory of them) where that reader is absent or does not recognise the directory."""
    npz = sorted(glob.glob(os.path.join(path, "*.npz"))) if os.path.isdir(path) else (
        [path] if str(path).endswith(".npz") else [])
    if os.path.isdir(path):
        try:
            return load_dataset(path)
        except Exception:
            if not npz:
                raise
    if not npz:
        raise ValueError(f"--data: {path} is not a dataset directory")
    return _NpzDataset(npz)


def load_profiles(path, predicted=None, planner: str | None = None,
                  levels: int = 30) -> ProfileSet:
    return from_dataset(load_dataset_any(path), predicted=predicted, planner=planner,
                        levels=levels)


def predicted_optima(ds, normaliser: str, model_dir: str | None = None):
    """Per-run predicted optimum of a ProfileDataset by the named normaliser, predicted once per
    workspace; None for ``ground_truth`` (the reference optimum itself)."""
    if normaliser in (None, "", "ground_truth"):
        return None

    norm = load_normaliser(normaliser, model_dir, robot=dataset_robot(ds))  # this data's robot

    fill_routes(norm, ((ds.workspace(wid), tuple(w["start"]), tuple(w["goal"]))
                       for wid, w in ds.workspaces.items()))
    per_ws = {}
    for wid, w in ds.workspaces.items():
        per_ws[wid] = float(norm.predict(ds.workspace(wid), tuple(w["start"]), tuple(w["goal"])))
    return np.array([per_ws.get(int(i), np.nan) for i in ds.workspace_id], dtype=float)


def held_out_rows(ds) -> np.ndarray:
    """Per-run flag: the run's workspace is in the project-wide held-out set
    (``datasets.is_held_out``: a hash of map, start and goal, so the normaliser, the policies
    and every evaluation agree, whatever the order of the datasets)."""
    flag = {wid: bool(is_held_out(ds.workspace(wid), w["start"], w["goal"]))
            for wid, w in ds.workspaces.items()}
    return np.array([flag.get(int(i), False) for i in ds.workspace_id], dtype=bool)


def profile_set(ds, pred=None, planner: str | None = None, levels: int = 30) -> ProfileSet:
    """The ProfileSet of ``planner``'s complete runs in a loaded dataset (one, concatenated, or
    derived for a shorter budget), q from the per-run prediction ``pred`` (None: ground truth),
    with the held-out flag on its rows: what `train`, `evaluate` and the budget study use."""
    out = from_dataset(ds, predicted=pred, planner=planner, levels=levels)
    # from_dataset keeps complete runs of that planner: recompute its row mask for the flag
    costs = np.asarray(ds.costs, dtype=float)
    ok = np.asarray(ds.ok, bool) & np.all(np.isfinite(costs), axis=1) & np.isfinite(ds.optimum)
    if pred is not None:
        ok &= np.isfinite(pred)
    if planner is not None:
        ok &= np.asarray(ds.planner).astype(str) == planner
    out.held_out = held_out_rows(ds)[ok]
    return out


def load_many(paths, planner: str | None = None, normaliser: str = "ground_truth",
              model_dir: str | None = None, levels: int = 30) -> ProfileSet:
    """Several dataset directories as one ProfileSet of one planner, with the held-out flag;
    workspace ids are made unique across the datasets."""
    parts = []
    for p in paths:
        try:
            parts.append(load_dataset(p))
        except Exception as exc:
            raise ValueError(f"--data: {p}: {exc}") from exc
    ds = ProfileDataset.concat(parts)
    out = profile_set(ds, predicted_optima(ds, normaliser, model_dir), planner, levels)
    out.spec = {"data": [manifest_path(p) for p in paths],
                "fingerprints": [d.spec.get("fingerprint") for d in parts],
                "normaliser": normaliser or "ground_truth"}
    return out


def planners_in(paths) -> list:
    """The planners whose runs the dataset directories hold."""
    names = set()
    for p in paths:
        names |= set(np.asarray(load_dataset(p).planner).astype(str).tolist())
    return sorted(names)
