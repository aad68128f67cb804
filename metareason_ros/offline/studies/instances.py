"""k planner instances per request: the profile of the best of k independent runs, derived from
k recorded runs of one workspace, and the stopping methods scored on it.

k instances with different seeds planning the same request at once (one per core, no path
sharing) keep the best path any of them has found. Their joint profile is derived from k runs
of one (workspace, planner) in a dataset (``best_of_k``): the elementwise minimum of the runs'
cost profiles, aligned on the time since the request. A run's step j lies at its first-solution
time plus j x R / T (R the running time, T the steps; the dataset's clock, the work clock for
the published data); before its first solution its cost is +inf. The joint profile starts at
the earliest first solution and runs R seconds after it (T steps, the same running time as one
instance: the same wall time on k cores); its step i holds, per instance, the last sample that
instance had taken at or before that time, so nothing is credited before it was found.

Groups (``instance_groups``): per (workspace, planner), k distinct runs per group; every
combination when there are at most ``max_groups`` of them (4 runs: k = 1: 4 groups, k = 2: 6,
k = 4: 1), else ``max_groups`` distinct combinations drawn with a generator seeded by
(seed, workspace id, planner). A failed run (no first solution) takes part as +inf throughout;
a group with no solution at all has no profile.

The study (``parallel_study``) follows the budget study's structure (``budget.py``): per k and
planner, the training and held-out sets as ``metareason train`` / ``evaluate`` build them (the
project-wide held-out split, the normaliser's prediction per workspace), fixed time and best
fixed time fitted on the k-instance training profiles, the shipped policies applied as they
are, DOS and the model-based method retrained on the k-instance training profiles, all scored
with ``protocol.evaluate``. A group is scored with the least of the workspace's reference
optimum and the final costs of the workspace's runs outside the group (the leave-one-out of
``datasets.scoring_optimum``, leaving out the whole group).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import time
import zlib
from itertools import combinations

import numpy as np

from metareason_ros.offline.reports import read_study_json, write_study_files
from metareason_ros.offline.studies.runner import (check_ws, load_datasets, run_record,
                                                   run_stages)
from metareason_ros.offline.generation.datasets import DatasetError
from metareason_ros.offline.evaluation.scoring import evaluate, stops_of, summarise
from metareason_ros.offline.training.policy_training import train_and_save
from metareason_ros.core.policies.registry import load_policy, load_policy_for
from metareason_ros.core.policies.simple import OraclePolicy
from metareason_ros.core.modelfiles import manifest_path
from metareason_ros.offline.training.profilesets import planners_in, predicted_optima, profile_set
from metareason_ros.offline.evaluation.gate import CellDiff
from metareason_ros.offline.evaluation.gate import judge
from metareason_ros.offline.evaluation.shipping import held_out_block, record
from metareason_ros.core.modelfiles import load_model, save_model
import tempfile

DEFAULT_KS = (1, 2, 4)
DEFAULT_WS = (0.8, 0.6, 0.4, 0.2)
DEFAULT_MAX_GROUPS = 6  # every pair of 4 runs
RETRAINED = ("dos", "model_based")  # retrained on the k-instance training profiles
SHIPPED = ("dos", "model_based")  # applied as shipped (trained on single runs)
SHIPPED_SUFFIX = "_shipped"
BASELINES = ("fixed_time", "best_fixed_time")  # fitted per k: G is measured against them


# ----------------------------------------------------------------------------- derivation
def draw_groups(n_runs: int, k: int, max_groups: int, rng) -> np.ndarray:
    """(G, k) positions 0..n_runs - 1, each row k distinct runs in increasing order, no row
    twice: every combination (lexicographic) when there are at most ``max_groups``, else
    ``max_groups`` of them drawn with ``rng``."""
    if k < 1 or max_groups < 1:
        raise ValueError(f"instances: k = {k} and max_groups = {max_groups} must be >= 1")
    if n_runs < k:
        return np.zeros((0, k), dtype=np.int64)
    total = math.comb(n_runs, k)
    if total <= max_groups:
        return np.array(list(combinations(range(n_runs), k)), dtype=np.int64).reshape(-1, k)
    seen, out = set(), []
    while len(out) < max_groups:  # max_groups < total: ends
        g = tuple(sorted(rng.choice(n_runs, size=k, replace=False).tolist()))
        if g not in seen:
            seen.add(g)
            out.append(g)
    return np.array(out, dtype=np.int64)


def _group_seed(seed: int, workspace_id: int, planner: str) -> list:
    return [int(seed) & 0xFFFFFFFF, int(workspace_id) & 0xFFFFFFFF,
            zlib.crc32(str(planner).encode())]


def instance_groups(workspace_id, planner, k: int, max_groups: int = DEFAULT_MAX_GROUPS,
                    seed: int = 0) -> np.ndarray:
    """(G, k) row indices: groups of k distinct runs of one (workspace, planner), drawn per
    pair as ``draw_groups`` does (runs in row order), pairs in order of first appearance."""
    wid = np.asarray(workspace_id, dtype=np.int64)
    pl = np.asarray(planner).astype(str)
    if wid.shape != pl.shape or wid.ndim != 1:
        raise ValueError("instances: workspace_id and planner must be (N,) arrays alike")
    keys = {}
    for i, key in enumerate(zip(wid.tolist(), pl.tolist())):
        keys.setdefault(key, []).append(i)
    out = []
    for (w, p), rows in keys.items():
        pos = draw_groups(len(rows), k, max_groups, np.random.default_rng(_group_seed(seed, w,
                                                                                      p)))
        out.append(np.asarray(rows, dtype=np.int64)[pos])
    return np.concatenate(out) if out else np.zeros((0, k), dtype=np.int64)


def best_of_k(costs, first_solution_time, running_time: float, groups):
    """The joint profile of each group of runs (alignment: the module docstring).

    costs (N, T + 1) per-run profiles from each run's first solution (non-finite rows: failed
    runs); first_solution_time (N,) seconds from the request (NaN or inf: no solution);
    groups (G, k) row indices. Returns (costs (G, T + 1), first solution time (G,), shift
    (G, k): steps by which each member's profile starts after the group's first solution;
    -1 for a member that never solved). A group none of whose runs solved gets NaN costs and
    NaN time (no profile)."""
    costs = np.asarray(costs, dtype=float)
    fst = np.asarray(first_solution_time, dtype=float)
    groups = np.asarray(groups, dtype=np.int64)
    if costs.ndim != 2 or fst.shape != (len(costs),):
        raise ValueError("instances: costs must be (N, T + 1) and first_solution_time (N,)")
    if groups.ndim != 2:
        raise ValueError("instances: groups must be (G, k) row indices")
    if not running_time > 0:
        raise ValueError(f"instances: running_time {running_time!r} must be positive")
    steps = costs.shape[1] - 1
    dt = running_time / steps
    solved = np.isfinite(fst) & np.all(np.isfinite(costs), axis=1)
    f = np.where(solved, fst, np.inf)[groups]  # (G, k)
    start = f.min(axis=1)  # (G,)
    any_solved = np.isfinite(start)
    with np.errstate(invalid="ignore"):
        # member step j = floor(i - d) = i - ceil(d), d the start offset in steps (tolerance:
        # an offset that is an integer up to rounding is that integer)
        d = (f - np.where(any_solved, start, 0.0)[:, None]) / dt
        shift = np.where(np.isfinite(d), np.ceil(d - 1e-9), -1).astype(np.int64)
    i = np.arange(steps + 1)
    j = i[None, None, :] - shift[:, :, None]  # (G, k, T + 1)
    live = (j >= 0) & (shift[:, :, None] >= 0)
    member = costs[groups]  # (G, k, T + 1)
    vals = np.where(live, np.take_along_axis(member, np.clip(j, 0, steps), axis=2), np.inf)
    out = vals.min(axis=1)
    out[~any_solved] = np.nan
    return out, np.where(any_solved, start, np.nan), shift


def group_optimum(reference, final_cost, ok, workspace_id, groups) -> np.ndarray:
    """(G,) optimum each group is scored with: the least of its workspace's ``reference`` (per
    row) and of the final costs of the workspace's runs outside the group (every planner)."""
    ref = np.asarray(reference, dtype=float)
    fin = np.where(np.asarray(ok, bool) & np.isfinite(final_cost),
                   np.asarray(final_cost, float), np.inf)
    wid = np.asarray(workspace_id, dtype=np.int64)
    groups = np.asarray(groups, dtype=np.int64)
    out = ref[groups[:, 0]].copy()
    order = np.argsort(wid, kind="stable")
    uw, starts = np.unique(wid[order], return_index=True)
    bounds = dict(zip(uw.tolist(), zip(starts.tolist(), np.r_[starts[1:], len(wid)].tolist())))
    for g, rows in enumerate(groups):
        a, b = bounds[int(wid[rows[0]])]
        idx = order[a:b]
        others = fin[idx[~np.isin(idx, rows)]]
        if len(others):
            out[g] = min(out[g], float(others.min()))
    return out


def at_instances(ds, k: int, max_groups: int = DEFAULT_MAX_GROUPS, seed: int = 0):
    """(ProfileDataset of the k-instance profiles, one row per group; groups (G, k) rows of
    ``ds``). Rows keep the workspace, planner and distribution of their runs; ``run_seed`` is
    the first member's; ``times`` the nominal grid. At k = 1 it is ``ds`` itself, row for
    row, with the same scoring optimum."""
    groups = instance_groups(ds.workspace_id, ds.planner, k, max_groups, seed)
    costs, fst, _ = best_of_k(ds.costs, ds.first_solution_time, ds.running_time, groups)
    keep = np.isfinite(fst)
    groups, costs, fst = groups[keep], costs[keep], fst[keep]
    if not len(groups):
        raise DatasetError(f"instances: no (workspace, planner) has {k} runs with a solution")
    ref = np.array([ds.workspaces[int(w)]["reference_optimum"] for w in ds.workspace_id],
                   dtype=float)
    opt = group_optimum(ref, ds.final_cost, ds.ok, ds.workspace_id, groups)
    lead = groups[:, 0]
    n = len(groups)
    times = np.broadcast_to(np.linspace(0.0, ds.running_time, ds.steps + 1),
                            (n, ds.steps + 1)).copy()
    derived = dataclasses.replace(
        ds, costs=costs, times=times, ok=np.ones(n, bool),
        status=np.full(n, "ok", dtype=object), workspace_id=ds.workspace_id[lead],
        run_seed=ds.run_seed[lead], first_solution_time=fst, final_cost=costs[:, -1],
        optimum=opt, distribution=ds.distribution[lead], planner=ds.planner[lead],
        events=np.full(n, None, dtype=object))
    return derived, groups


# ----------------------------------------------------------------------------- the study
class _KnownStops:
    """A policy whose stops on the test profiles are already known (per w): what
    ``protocol.evaluate`` scores, without running the policy a second time."""

    def __init__(self, name: str, stops: dict):
        self.name = name
        self.stops = stops

    def stop_steps(self, costs, contexts) -> np.ndarray:
        return self.stops[float(contexts[0].w)]


def _stops(name, pol, test, ws, cache_dir, identity) -> dict:
    """{w: (N,) stop steps} of ``pol`` on ``test``, kept under ``cache_dir`` keyed by the test
    profiles' hash and the policy's ``identity`` (its model file's array hash, or its fit)."""
    key = f"{test.hash()}|{identity}"
    path = os.path.join(cache_dir, f"{name}.npz") if cache_dir else None
    if path and os.path.exists(path):
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) == key and z["stops"].shape == (len(ws), len(test)):
                return {float(w): z["stops"][i] for i, w in enumerate(ws)}
    out = {float(w): np.asarray(stops_of(pol, test, w), dtype=np.int64) for w in ws}
    if path:
        os.makedirs(cache_dir, exist_ok=True)
        tmp = path + ".tmp.npz"
        np.savez(tmp, key=np.array(key), stops=np.stack([out[float(w)] for w in ws]))
        os.replace(tmp, path)
    return out


def _identity(pol) -> str:
    man = getattr(pol, "manifest", None) or {}
    if man.get("arrays_sha256"):
        return str(man["arrays_sha256"])
    return _fingerprint({"name": getattr(pol, "name", ""),
                         "arrays": {k: np.asarray(v).tolist()
                                    for k, v in (pol.arrays() if hasattr(pol, "arrays")
                                                 else {}).items()}})


def _stage_metrics(stops: dict, test, ws, running_time: float) -> dict:
    """Per w and method: mean cost over optimum at the stop and the planning time (from the
    first solution, and from the request)."""
    dt = running_time / test.steps
    fst = test.first_solution_time
    out = {}
    for w in ws:
        rows = {}
        for name, by_w in stops.items():
            s = by_w[float(w)]
            c = test.costs[np.arange(len(test)), s]
            rows[name] = {"cost_over_optimum": float(np.mean(c / test.optimum)),
                          "planning_time_s": float(np.mean(s * dt)),
                          "time_from_request_s": float(np.mean(fst + s * dt))}
        out[str(w)] = rows
    return out


def run_stage(task: dict):
    """One (k, planner) stage: fit the baselines, retrain DOS and the model-based method on
    the k-instance training profiles (or load them from the checkpoint's model files), load
    the shipped policies, score all on the held-out profiles. Returns a JSON-ready dict."""

    t0 = time.monotonic()
    if task.get("threads"):
        import torch  # torch: ~0.9 s to import, only where a network runs

        torch.set_num_threads(int(task["threads"]))
    train, test, ws, k = task["train"], task["test"], task["ws"], task["k"]
    planner = task["planner"]
    pols, info = {}, {}
    out_dir = os.path.join(task["models_out"], str(k), "policies", planner)
    for m in BASELINES:  # fitted on these profiles (kept as files)
        path = os.path.join(out_dir, f"{m}.npz")
        os.makedirs(out_dir, exist_ok=True)
        _, pols[m], _ = train_and_save(m, train, path, ws, seed=task["seed"],
                                       command=task.get("command"))
    for m in task["shipped"]:
        pols[m + SHIPPED_SUFFIX] = load_policy_for(task["models"], m, planner)
    for m in task["retrain"]:
        shipped_hash = ((getattr(pols.get(m + SHIPPED_SUFFIX), "manifest", None) or {})
                        .get("data") or {}).get("hash")
        if shipped_hash == train.hash() or (k == 1 and not task.get("retrain_k1")):
            # the shipped file was trained on single runs of these training workspaces: at
            # k = 1 it is the retrained one (unless asked to train again)
            pols[m] = pols[m + SHIPPED_SUFFIX]
            same = shipped_hash == train.hash()
            info[m] = {"source": "shipped" + (f" (data hash {shipped_hash}: these training "
                                              "profiles)" if same else " (single runs)"),
                       "seconds": 0.0, **_training_record(
                           getattr(pols[m + SHIPPED_SUFFIX], "manifest", None) or {})}
            continue
        path = os.path.join(out_dir, f"{m}.npz")
        opts = dict((task.get("method_opts") or {}).get(m) or {})
        if os.path.exists(path):
            pol, man = load_policy(path, method=m)
            if (man.get("data") or {}).get("hash") == train.hash() and \
                    man.get("study_opts", {}) == opts:
                pols[m] = pol
                info[m] = {"source": path, "seconds": man.get("train_seconds"),
                           "opts": opts, "reused": True, **_training_record(man)}
                continue
        os.makedirs(out_dir, exist_ok=True)
        _, pol, tinfo = train_and_save(m, train, path, ws, seed=task["seed"],
                                       command=task.get("command"), **opts)
        if opts:  # the options the study trained with, so a resume knows the file

            man, arrays = load_model(path, method=m)
            for key in ("arrays", "arrays_sha256"):
                man.pop(key, None)
            save_model(path, {**man, "study_opts": opts}, arrays)
        pol, man = load_policy(path, method=m)
        pols[m] = pol
        info[m] = {"source": path, "seconds": tinfo["seconds"], "opts": opts,
                   **_training_record(man)}
    cache = task.get("stops_dir")
    cache = os.path.join(cache, f"k{k}", planner) if cache else None
    stops = {"oracle": _stops("oracle", OraclePolicy(), test, ws, None, "")}
    for name, pol in pols.items():
        stops[name] = _stops(name, pol, test, ws, cache, _identity(pol))
    known = {n: _KnownStops(n, s) for n, s in stops.items() if n != "oracle"}
    rows = evaluate(known, test, ws)
    extra = _stage_metrics(stops, test, ws, test.running_time)
    for w, r in rows.items():
        for name, m in extra[w].items():
            r[name].update(m)
    return {"k": k, "planner": planner, "rows": rows, "training": info,
            "first_solution_time_s": float(np.mean(test.first_solution_time)),
            "test_profiles": len(test), "test_workspaces": int(len(np.unique(
                test.workspace_id))),
            "training_profiles": len(train),
            "training_workspaces": int(len(np.unique(train.workspace_id))),
            "wall_s": round(time.monotonic() - t0, 2)}


def _training_record(manifest: dict) -> dict:
    """What a retrained file's manifest says of its training: the out-of-fold validation G
    against best fixed time (DOS: the members' mean, each on its own fold) and the steps run,
    so options can be chosen on the training workspaces, never on the held-out ones."""
    val = manifest.get("validation") or {}
    out = {}
    if isinstance(val.get("G_vs_best_fixed_time"), (int, float)):
        out["validation_G_best_fixed_time"] = float(val["G_vs_best_fixed_time"])
    steps = (manifest.get("params") or {}).get("steps_run")
    if isinstance(steps, (int, float)):
        out["steps_run"] = int(steps)
    return out


def _cell_summary(stages: list, ks) -> dict:
    """mean_U, mean_G (vs fixed time), mean_G_best_fixed_time, cost over optimum, planning
    time and first solution per k and method: means over the (planner, w) cells."""
    out = {key: {} for key in ("mean_U", "mean_G", "mean_G_best_fixed_time",
                               "mean_cost_over_optimum", "mean_planning_time_s",
                               "mean_time_from_request_s", "mean_first_solution_time_s",
                               "below_fixed_time")}
    for k in ks:
        kk = str(k)
        mine = [s for s in stages if s["k"] == k]
        if not mine:
            continue
        results = {s["planner"]: s["rows"] for s in mine}
        names = list(next(iter(next(iter(results.values())).values())))
        cells = [r for res in results.values() for r in res.values()]
        for key, field in (("mean_U", "mean"), ("mean_G", "G_fixed_time"),
                           ("mean_G_best_fixed_time", "G_best_fixed_time"),
                           ("mean_cost_over_optimum", "cost_over_optimum"),
                           ("mean_planning_time_s", "planning_time_s"),
                           ("mean_time_from_request_s", "time_from_request_s")):
            out[key][kk] = {m: _mean([c[m][field] for c in cells if m in c]) for m in names}
        out["mean_first_solution_time_s"][kk] = _mean(
            [s["first_solution_time_s"] for s in mine for _ in s["rows"]])
        out["below_fixed_time"][kk] = {m: summarise(results, m)["cells_below_fixed_time"]
                                       for m in names}
    return out


def _mean(x) -> float:
    x = np.asarray([v for v in x if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else float("nan")


def targets(summary: dict, gain: float = 0.03, g_min: float = 0.3, k_gain: str = "2",
            k_g: str = "4") -> dict:
    """The acceptance checks: at k = ``k_gain`` the mean U of the shipped DOS (and of fixed
    time, fitted per k) at least ``gain`` over k = 1, the same running time; at k = ``k_g``
    some method (not the oracle) with mean G vs fixed time >= ``g_min``."""
    U, G = summary["mean_U"], summary["mean_G"]
    out = {}
    if "1" in U and k_gain in U:
        for m in ("dos" + SHIPPED_SUFFIX, "fixed_time"):
            if m in U["1"] and m in U[k_gain]:
                d = U[k_gain][m] - U["1"][m]
                out[f"U_gain_k{k_gain}_{m}"] = {"value": d, "target": gain, "met": d >= gain}
    if k_g in G:
        best = max(((m, g) for m, g in G[k_g].items() if m != "oracle" and np.isfinite(g)),
                   key=lambda mg: mg[1], default=(None, float("nan")))
        out[f"max_G_k{k_g}"] = {"method": best[0], "value": best[1], "target": g_min,
                                "met": bool(best[1] >= g_min)}
    return out


def split_method_opts(method_opts) -> tuple:
    """({method: opts} for every k, {k: {method: opts}} for one k) from ``method_opts``, whose
    keys are method names or instance counts (an int key holds that k's {method: opts})."""
    common, per_k = {}, {}
    for key, opts in (method_opts or {}).items():
        if isinstance(key, bool) or not isinstance(key, (str, int)):
            raise ValueError(f"method_opts: {key!r} is neither a method name nor a k")
        if isinstance(key, int):
            per_k[key] = {m: dict(o) for m, o in opts.items()}
        else:
            common[key] = dict(opts)
    return common, per_k


def opts_for_k(common: dict, per_k: dict, k: int) -> dict:
    """The training options of the k stages: the common ones, overridden key by key by k's."""
    out = {m: dict(o) for m, o in common.items()}
    for m, o in (per_k.get(int(k)) or {}).items():
        out.setdefault(m, {}).update(o)
    return out


def _fingerprint(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def parallel_study(dataset_dirs, ks=DEFAULT_KS, ws=DEFAULT_WS, planners=None,
                   normaliser: str = "cnn", normaliser_models: str | None = None,
                   models: str = "models", seed: int = 2021,
                   max_groups: int = DEFAULT_MAX_GROUPS, train_groups: int | None = None,
                   retrain=RETRAINED, method_opts: dict | None = None,
                   retrain_k1: bool = False, checkpoint: str | None = None,
                   progress: bool = True, argv=None, workers: int = 1) -> dict:
    """Score every method on the k-instance profiles for each k (module docstring); a
    JSON-ready dict (pass it through ``offline.reports.finite``). ``train_groups``: at most this
    many groups per (workspace, planner) in the training sets for k > 1 (default
    ``max_groups``: fewer make retraining cheaper; k = 1 trains on every run).
    ``method_opts``: {method: training options}, and {k: {method: options}} for one k only
    (they override the common ones there). At k = 1 the shipped models stand for the
    retrained ones (they were trained on single runs) unless ``retrain_k1``. ``checkpoint``:
    a directory where each finished (k, planner) stage, each model file and each policy's
    stops are kept, so a rerun does only what is missing."""

    t_start = time.monotonic()
    ks = [int(k) for k in ks]
    if not ks or any(k < 1 for k in ks):
        raise ValueError(f"--k: give instance counts of 1 or more, got {ks}")
    ws = check_ws(ws)
    if int(max_groups) < 1:
        raise ValueError(f"--max-groups: {max_groups} must be 1 or more")
    bad = [m for m in retrain if m not in RETRAINED]
    if bad:
        raise ValueError(f"--retrain: {bad} not among {list(RETRAINED)}")
    dataset_dirs, parts, full, spec = load_datasets(dataset_dirs)
    planners = list(planners or planners_in(dataset_dirs))
    spec["normaliser"] = normaliser or "ground_truth"
    train_groups = int(max_groups if train_groups is None else train_groups)
    if train_groups < 1:
        raise ValueError(f"--train-groups: {train_groups} must be 1 or more")
    method_opts, k_opts = split_method_opts(method_opts)
    config = {**spec, "ws": ws, "seed": seed, "max_groups": int(max_groups),
              "train_groups": train_groups, "models": manifest_path(models)}
    fp = _fingerprint(config)

    def run_key(opts):
        return _fingerprint({"retrain": list(retrain), "method_opts": opts,
                             "retrain_k1": bool(retrain_k1)})
    ck = os.path.join(checkpoint, fp) if checkpoint else None
    pred_rows = _predicted(full, normaliser, normaliser_models or models, ck, progress)
    if ck:
        models_out = os.path.join(ck, "models")
    else:
        models_out = tempfile.mkdtemp(prefix="parallel_models_")
    command = " ".join(argv) if argv else None

    tasks, groups_per_ws = [], {}
    for k in ks:
        sets = {}
        # k = 1: every run trains (its groups are the runs; Table III's training set)
        for part, n_groups in (("test", int(max_groups)),
                               ("train", train_groups if k > 1 else int(max_groups))):
            if part == "train" and n_groups == int(max_groups):
                sets["train"] = sets["test"]
                continue
            derived, groups = at_instances(full, k, n_groups, seed)
            pred = None if pred_rows is None else pred_rows[groups[:, 0]]
            sets[part] = (derived, groups, pred)
        derived, groups, _ = sets["test"]
        pairs = set(zip(derived.workspace_id.tolist(), np.asarray(derived.planner).tolist()))
        groups_per_ws[str(k)] = round(len(groups) / max(len(pairs), 1), 3)
        k_method_opts = opts_for_k(method_opts, k_opts, k)
        for planner in planners:
            split = {}
            for part, (derived, groups, pred) in sets.items():
                data = profile_set(derived, pred, planner)
                data.spec = {**spec, "instances": k, "groups": len(groups),
                             "max_groups": int(max_groups) if part == "test" else train_groups,
                             "group_seed": seed}
                fst = derived.first_solution_time[_rows_of(derived, pred, planner)]
                mask = data.held_out if part == "test" else ~data.held_out
                split[part] = data.subset(mask)
                split[part].first_solution_time = fst[mask]
            train, test = split["train"], split["test"]
            if not len(train) or not len(test):
                print(f"parallel-study: k = {k}, {planner}: no training or no held-out "
                      "profiles; skipped", file=sys.stderr)
                continue
            tasks.append({"k": k, "planner": planner, "train": train, "test": test, "ws": ws,
                          "seed": seed, "retrain": list(retrain), "shipped": list(SHIPPED),
                          "models": models, "models_out": models_out, "command": command,
                          "method_opts": k_method_opts, "run_key": run_key(k_method_opts),
                          "retrain_k1": bool(retrain_k1),
                          "stops_dir": os.path.join(ck, "stops") if ck else None,
                          "threads": 1 if workers > 1 else None})
    if not tasks:
        raise ValueError("nothing to evaluate: no held-out profiles for any k and planner")

    done = {}
    todo = []
    for i, t in enumerate(tasks):
        path = _stage_path(ck, t)
        if path and os.path.exists(path):
            with open(path, encoding="utf-8") as f:
                done[i] = json.load(f)
            _say(progress, f"k = {t['k']}, {t['planner']}: from the checkpoint {path}")
        else:
            todo.append(i)

    def accept(i, out):
        done[i] = json.loads(json.dumps(out, default=_plain))  # as the checkpoint holds it
        path = _stage_path(ck, tasks[i])
        if path:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            tmp = path + ".tmp"
            with open(tmp, "w", encoding="utf-8") as f:
                json.dump(done[i], f)
            os.replace(tmp, path)
        trained = {m: v.get("seconds") for m, v in out["training"].items()}
        _say(progress, f"[{len(done)}/{len(tasks)}] k = {out['k']}, {out['planner']}: "
                       f"{out['training_profiles']} train / {out['test_profiles']} test "
                       f"profiles, training s {trained}, {out['wall_s']:.0f} s")

    run_stages(run_stage, tasks, todo, workers, accept,
               index_of=lambda out: _find(tasks, out))

    stages = [done[i] for i in range(len(tasks))]
    summary = _cell_summary(stages, ks)
    cells = {}
    for s in stages:
        cells.setdefault(str(s["k"]), {})[s["planner"]] = {
            "cells": s["rows"], "first_solution_time_s": s["first_solution_time_s"],
            "test_profiles": s["test_profiles"], "test_workspaces": s["test_workspaces"],
            "training_profiles": s["training_profiles"],
            "training_workspaces": s["training_workspaces"], "training": s["training"]}
    return {**summary, "targets": targets(summary), "instances": cells,
            "meta": {"datasets": spec["data"], "fingerprints": spec["fingerprints"],
                     "normaliser": spec["normaliser"], "ks": [str(k) for k in ks],
                     "ws": [str(w) for w in ws], "planners": planners, "seed": seed,
                     "max_groups": int(max_groups), "train_groups": train_groups,
                     "groups_per_workspace": groups_per_ws, "method_opts": method_opts,
                     "method_opts_per_k": {str(k): o for k, o in sorted(k_opts.items())},
                     "retrain_k1": bool(retrain_k1),
                     "retrained": list(retrain), "shipped": [m + SHIPPED_SUFFIX
                                                             for m in SHIPPED],
                     "shipped_models": manifest_path(models), "config_fingerprint": fp,
                     "models_out": manifest_path(models_out),
                     "stages_wall_s": round(sum(s["wall_s"] for s in stages), 2),
                     **run_record(argv, t_start)}}


def _predicted(full, normaliser, model_dir, ck, progress):
    """The normaliser's per-run prediction (``policies.data.predicted_optima``), kept in the
    checkpoint: the footprint routes behind it take minutes on these datasets."""
    path = os.path.join(ck, "predicted.npy") if ck else None
    if path and os.path.exists(path):
        pred = np.load(path, allow_pickle=False)
        if pred.shape == (len(full.costs),):
            return pred
    t0 = time.monotonic()
    pred = predicted_optima(full, normaliser, model_dir)
    _say(progress, f"normaliser {normaliser}: {time.monotonic() - t0:.0f} s")
    if path and pred is not None:
        os.makedirs(ck, exist_ok=True)
        np.save(path + ".tmp.npy", pred)
        os.replace(path + ".tmp.npy", path)
    return pred


def _find(tasks, out) -> int:
    return next(i for i, t in enumerate(tasks) if t["k"] == out["k"]
                and t["planner"] == out["planner"])


def _rows_of(ds, pred, planner) -> np.ndarray:
    """The rows ``policies.data.profile_set`` keeps (complete runs of ``planner``)."""
    costs = np.asarray(ds.costs, dtype=float)
    ok = np.asarray(ds.ok, bool) & np.all(np.isfinite(costs), axis=1) & np.isfinite(ds.optimum)
    if pred is not None:
        ok &= np.isfinite(pred)
    return ok & (np.asarray(ds.planner).astype(str) == planner)


def _plain(o):
    """JSON for numpy scalars and arrays (NaN stays NaN: the CLI makes it null at the end)."""
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _stage_path(ck, task) -> str | None:
    return os.path.join(ck, "stages", task["run_key"],
                        f"k{task['k']}_{task['planner']}.json") if ck else None


def _say(enabled: bool, text: str) -> None:
    if enabled:
        print(f"parallel-study {text}", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- model sets
def ship_candidates(study: dict) -> list:
    """The per-k model files a study offers for shipping (k > 1), each with its held-out cells
    for the gate (``gate.CellDiff``: the paired difference to fixed time) and, for a retrained
    method, whether its mean U over the planner's held-out cells beats the shipped one's (only
    then is it offered: ``better``). The baselines (fitted on that k's profiles) are always
    offered."""
    out = []
    for kk, per_planner in study["instances"].items():
        if int(kk) <= 1:
            continue
        for planner, st in per_planner.items():
            cells = st["cells"]
            src_dir = os.path.join(study["meta"]["models_out"], kk, "policies", planner)
            for m in BASELINES + tuple(st["training"]):
                ref = m + SHIPPED_SUFFIX
                u = _mean([c[m]["mean"] for c in cells.values() if m in c])
                u_ref = _mean([c[ref]["mean"] for c in cells.values() if ref in c])
                diffs = [CellDiff(planner, float(w), _num(c[m].get("diff_fixed_time")),
                                  _num(c[m].get("diff_fixed_time_ci")), _num(c[m]["mean"]),
                                  _num(c["fixed_time"]["mean"]))
                         for w, c in cells.items() if m in c and "fixed_time" in c]
                out.append({"k": int(kk), "planner": planner, "method": m,
                            "src": os.path.join(src_dir, f"{m}.npz"), "cells": diffs,
                            "U": u, "U_shipped": u_ref if np.isfinite(u_ref) else None,
                            "better": m in BASELINES or bool(u > u_ref),
                            "instances": {
                                "k": int(kk), "max_groups": study["meta"]["max_groups"],
                                "train_groups": study["meta"].get("train_groups"),
                                "groups_per_workspace":
                                    study["meta"]["groups_per_workspace"][kk],
                                "group_seed": study["meta"]["seed"],
                                "held_out_U": u, "held_out_U_single_run_model":
                                    u_ref if np.isfinite(u_ref) else None}})
    return out


def _num(x) -> float:
    return float(x) if isinstance(x, (int, float)) and x is not None else math.nan


# ----------------------------------------------------------------------------- report
def _order(names) -> list:
    first = ["oracle", "dos", "dos" + SHIPPED_SUFFIX, "model_based",
             "model_based" + SHIPPED_SUFFIX, "fixed_time", "best_fixed_time"]
    return [n for n in first if n in names] + [n for n in names if n not in first]


def markdown(study: dict) -> str:
    def f(x, fmt="{:.3f}"):
        return "n/a" if x is None or not np.isfinite(x) else fmt.format(x)

    m = study["meta"]
    lines = ["# k planner instances: the best of k runs", "",
             "The profile of k instances: the elementwise minimum of k runs' cost profiles of "
             "one workspace, aligned on the time since the request (+inf before a run's first "
             "solution); the same running time after the first solution. Groups of k runs "
             f"per (workspace, planner): {m['groups_per_workspace']}. Held-out split of "
             f"Table III; normaliser {m['normaliser']}. Means over the (planner, w) cells. "
             "G: gap closed vs fixed time / vs best fixed time, both fitted on the same k's "
             "training profiles. `_shipped`: the shipped single-run models applied as they "
             "are; dos, model_based: retrained on the k-instance training profiles.", ""]
    ks = list(study["mean_U"])
    names = _order(list(study["mean_U"][ks[0]]))
    lines += ["| k | method | mean U | mean G vs fixed time | mean G vs best fixed time | "
              "cost / optimum at the stop | planning time after the first solution (s) | "
              "time from the request to the stop (s) | cells below fixed time |",
              "|---|---|---|---|---|---|---|---|---|"]
    for k in ks:
        for n in names:
            below = (study.get("below_fixed_time") or {}).get(k, {}).get(n) or []
            lines.append(
                f"| {k} | {n} | {f(study['mean_U'][k].get(n))} | "
                f"{f(study['mean_G'][k].get(n))} | "
                f"{f(study['mean_G_best_fixed_time'][k].get(n))} | "
                f"{f(study['mean_cost_over_optimum'][k].get(n))} | "
                f"{f(study['mean_planning_time_s'][k].get(n))} | "
                f"{f(study['mean_time_from_request_s'][k].get(n))} | "
                f"{', '.join(below) if below else 'none'} |")
    lines += ["", "First solution (s from the request, mean over the cells): " + ", ".join(
        f"k = {k}: {f(study['mean_first_solution_time_s'][k])}" for k in ks) + ".", ""]
    if study.get("targets"):
        lines += ["Checks:", ""]
        for key, t in study["targets"].items():
            who = f" ({t['method']})" if t.get("method") else ""
            lines.append(f"- {key}{who}: {f(t['value'])} (target {t['target']:g}): "
                         f"{'met' if t['met'] else 'not met'}")
        lines.append("")
    for k in ks:
        lines += [f"## k = {k}: mean U per cell (G vs fixed time)", ""]
        for planner, st in study["instances"][k].items():
            cells = st["cells"]
            cn = _order(list(next(iter(cells.values()))))
            lines += [f"### {planner} ({st['test_profiles']} test profiles from "
                      f"{st['test_workspaces']} workspaces; {st['training_profiles']} "
                      "training profiles)", "",
                      "| w | " + " | ".join(cn) + " |", "|---|" + "---|" * len(cn)]
            for w, c in cells.items():
                lines.append(f"| {w} | " + " | ".join(
                    f"{c[n]['mean']:.3f}" + ("" if n == "oracle" else
                                             f" ({f(c[n]['G_fixed_time'], '{:.2f}')})")
                    for n in cn) + " |")
            lines.append("")
    trained = [(k, planner, name, t) for k in ks
               for planner, st in study["instances"][k].items()
               for name, t in (st.get("training") or {}).items()
               if "validation_G_best_fixed_time" in t]
    if trained:
        lines += ["## Retrained models", "", "Out-of-fold validation G against best fixed "
                  "time on the training workspaces (what chooses training options; the "
                  "held-out cells above never do), the steps the last member ran, the "
                  "options given.", "",
                  "| k | planner | method | validation G | steps | options |",
                  "|---|---|---|---|---|---|"]
        for k, planner, name, t in trained:
            opts = ", ".join(f"{key}={v}" for key, v in sorted((t.get("opts") or {}).items()))
            lines.append(f"| {k} | {planner} | {name} | "
                         f"{f(t['validation_G_best_fixed_time'])} | {t.get('steps_run', '')} | "
                         f"{opts or 'the shipped settings'} |")
        lines.append("")
    ship = study.get("shipped_model_sets")
    if ship:
        lines += ["## Model sets per k", "", "Each file through the shipping gate (not below "
                  "fixed time beyond the noise in any held-out cell); a retrained method only "
                  "where its mean U over the planner's held-out cells beats the shipped "
                  "single-run model's.", "",
                  "| k | planner | method | U | U of the single-run model | written |",
                  "|---|---|---|---|---|---|"]
        for r in ship:
            lines.append(f"| {r['k']} | {r['planner']} | {r['method']} | {f(r['U'])} | "
                         f"{f(r.get('U_shipped'))} | {r['written'] or r.get('why', '')} |")
        lines.append("")
    lines += [f"Data: {', '.join(m['datasets'])}; w {', '.join(m['ws'])}; seed {m['seed']}; "
              f"{m['wall_s']:.0f} s on {m['machine']['machine']} ({m['machine']['cpus']} "
              f"CPUs; the stages, checkpointed, took {m.get('stages_wall_s', 0):.0f} s when "
              f"they ran), {m['date']}.", ""]
    return "\n".join(lines)


__all__ = ["best_of_k", "draw_groups", "group_optimum", "instance_groups", "at_instances",
           "parallel_study", "run_stage", "targets", "DEFAULT_KS", "markdown",
           "ship_candidates"]


CHECKS = "reports/checks.json"  # the shipping gate's record of every shipped file


def ship_model_sets(study: dict, dest: str, evaluation: str, checks: str = CHECKS,
                    log=print) -> list:
    """Write the per-k model sets, ``dest/<k>/policies/<planner>/<method>.npz``, through the
    shipping gate (offline/evaluation/shipping.py: the manifest's ``held_out`` record;
    ``reports/checks.json`` each file's outcome); a retrained method only where it beats the
    single-run model (else a file left from an earlier run is removed). The manifest gains
    ``instances``: k, the groups and the held-out mean U beside the single-run model's."""

    rows, outcomes = [], {}
    for c in ship_candidates(study):
        k, planner, m = c["k"], c["planner"], c["method"]
        k_dest = os.path.join(dest, str(k))
        dst = os.path.join(k_dest, "policies", planner, f"{m}.npz")
        r = judge(manifest_path(dst), m, planner, c["cells"])
        row = {"k": k, "planner": planner, "method": m, "U": c["U"],
               "U_shipped": c["U_shipped"], "written": None}
        if not c["better"]:
            row["why"] = "not better than the single-run model on the held-out cells"
        elif not r.ships:
            row["why"] = f"refused by the gate: {r.message()}"
            log(f"gate: {r.message()}")
        elif not os.path.exists(c["src"]):
            row["why"] = f"no model file at {c['src']}"
        else:
            man, arrays = load_model(c["src"], method=m)
            man = {key: v for key, v in man.items() if key not in (
                "arrays", "arrays_sha256", "format", "format_version")}
            man["held_out"] = held_out_block(r, evaluation)
            man["instances"] = c["instances"]
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            save_model(dst, man, arrays)
            row["written"] = manifest_path(dst)
            outcomes.setdefault(k_dest, []).append({**r.to_dict(), "shipped": True,
                                                    "candidate": manifest_path(c["src"])})
        if row["written"] is None and os.path.exists(dst):
            os.remove(dst)  # an earlier run's file: this study does not offer it
        rows.append(row)
    for k_dest, outs in outcomes.items():
        record(checks, outs, k_dest)
    return rows


def read_study(path: str) -> dict:
    """The JSON of an earlier parallel study (`metareason parallel-study --from-json`); a file
    that cannot be read or is not one is a ValueError naming it."""
    return read_study_json(path, ("mean_U", "mean_G", "instances", "meta"), "parallel-study")


def write_study(study: dict, json_path: str | None = None, out: str | None = None) -> str:
    """The study's JSON and report (:func:`markdown`), each where a path is given; returns the
    report."""
    return write_study_files(study, markdown(study), json_path, out)


__all__ += ["ship_model_sets", "read_study", "write_study", "CHECKS"]
