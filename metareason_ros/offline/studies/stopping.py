"""Why learned stopping gains little over fixed time, measured on Table III's split.

On the held-out workspaces of Table III (the same datasets, planners and w values, the
shipped fixed time, best fixed time and DOS scored with q through the floored CNN exactly as
`metareason evaluate` scores them, G against the shipped fixed time):

1. The oracle's stop step and its paired gain over fixed time, decomposed into the variance
   between the seeds of one workspace and between workspaces
   (``offline.evaluation.variance``: the one-way random-effects ANOVA estimator), and the share of
   the oracle's gain that comes from runs whose best stop lies after fixed time's.
2. A flexible learner of the past: fitted continuation values with gradient-boosted trees
   (LightGBM; ``requirements-analysis.txt``). Per (planner,
   w) it regresses, on the history as the policy sees it, the advantage of continuing (the
   utility of the stop that the current rule would make after this step, minus stopping now),
   and stops once the predicted advantage is at most tau. Approximate policy iteration from the
   best fixed time: each round's targets follow the previous round's rule. Tree size, the round
   and tau are chosen on a validation split of the training workspaces (20%, never a test
   workspace). It learns with q from the true optimum (the training workspaces' CNN floor would
   cost 45 min of routes; the normaliser moves utility by at most 0.001, Table IIa) and is
   scored twice: seeing the true optimum (``gbt``, more than a deployed policy has) and seeing
   the CNN, as DOS does (``gbt/cnn``).
3. The same learner fitted and tuned on the test profiles themselves (``gbt@test``, an upper
   reference: it has seen the outcomes it is scored on), and a learning curve over the share of
   the fitting workspaces (``gbt@0.25``, ``gbt@0.5``; ``gbt`` is 1).
4. A rule that knows the map perfectly and nothing of the run: per test workspace, the best
   fixed time of the other seeds on that same workspace (``workspace_fixed_time@loo``).

    .venv/bin/python -m metareason_ros.offline.studies.stopping --out reports/stopping_analysis

Writes OUT.json and OUT.md.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass

import numpy as np

from metareason_ros.core.normalise.named import load_normaliser
from metareason_ros.core.normalise.normalisers import fill_routes
from metareason_ros.core.planning.profile import features as profile_features
from metareason_ros.core.policies.base import gain_ratio, levels_of
from metareason_ros.core.policies.registry import load_policy_for
from metareason_ros.offline.evaluation.scoring import evaluate, summarise
from metareason_ros.offline.evaluation.variance import variance_components, within_share_ci
from metareason_ros.offline.generation.datasets import (ProfileDataset, dataset_robot,
                                                        load_dataset)
from metareason_ros.offline.reports import finite
from metareason_ros.offline.training.profilesets import held_out_rows, load_many, profile_set

WS = (0.8, 0.6, 0.4, 0.2)
ENVS = ("two_passages", "forest", "maze", "bugtrap", "rooms")
FEATURES = ("q", "t", "jump", "flatness", "improvements", "rise_5", "rise_20", "rate", "gain",
            "log_predicted")


@dataclass(frozen=True)
class TreeConfig:
    """One point of the tuning grid of the gradient-boosted trees."""

    max_leaf_nodes: int = 31
    max_iter: int = 150
    learning_rate: float = 0.1
    min_samples_leaf: int = 50


GRID = (TreeConfig(15, 100), TreeConfig(63, 200))
TAUS = (-0.01, -0.005, -0.0025, 0.0, 0.0025, 0.005, 0.01, 0.02)


def _log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------- what the rule sees
def past_features(levels, gain, predicted, Q: int, T: int) -> np.ndarray:
    """(N, T + 1, F) float32: at step i only samples 0..i enter (lags look back, never ahead)."""
    lv = np.asarray(levels, dtype=np.int64)
    f = profile_features(lv.astype(float))
    q = lv / Q
    t = np.broadcast_to(np.arange(T + 1) / T, q.shape)
    jump = (lv - f["q_prev"]) / Q
    impr = np.cumsum(lv - f["q_prev"] > 0, axis=1)

    def rise(lag):
        idx = np.maximum(np.arange(T + 1) - lag, 0)
        return q - q[:, idx]

    n = len(lv)
    g = np.broadcast_to(np.asarray(gain, float).reshape(n, 1), q.shape)
    lp = np.broadcast_to(np.log(np.maximum(np.asarray(predicted, float), 1e-9)).reshape(n, 1),
                         q.shape)
    rate = q / np.maximum(t, 1.0 / T)
    return np.stack([q, t, jump, f["flatness"] / T, impr, rise(5), rise(20), rate, g, lp],
                    -1).astype(np.float32)


def data_features(data) -> np.ndarray:
    return past_features(data.levels_seen, data.gain_ratio(), data.predicted, data.levels,
                         data.steps)


def follow_values(U, stop) -> np.ndarray:
    """G[:, i]: the utility at the first stop after step i of the rule ``stop`` (N, T + 1, bool,
    the last column True); G[:, T] = U[:, T]. One backward pass."""
    T = U.shape[1] - 1
    G = np.empty_like(U)
    G[:, T] = U[:, T]
    for i in range(T - 1, -1, -1):
        G[:, i] = np.where(stop[:, i + 1], U[:, i + 1], G[:, i + 1])
    return G


def first_stop(stop) -> np.ndarray:
    stop = stop.copy()
    stop[:, -1] = True
    return np.argmax(stop, axis=1)


def fixed_stop(n: int, T: int, step: int) -> np.ndarray:
    return np.broadcast_to(np.arange(T + 1) >= step, (n, T + 1)).copy()


def _rows(n: int, T: int, rng, dense: int = 40, extra: int = 20):
    """Training rows per profile: every step below ``dense`` (where fixed time and most oracle
    stops lie) and ``extra`` random later ones, weighted to stand for all the later steps."""
    dense = min(dense, T)
    late = np.arange(dense, T)
    m = min(extra, len(late))
    head = np.arange(dense)
    wts = np.concatenate([np.ones(dense), np.full(m, len(late) / max(m, 1))])
    ri, ci = [], []
    for r in range(n):
        cols = head if m == 0 else np.concatenate([head, rng.choice(late, m, replace=False)])
        ri.append(np.full(len(cols), r))
        ci.append(cols)
    return np.concatenate(ri), np.concatenate(ci), np.tile(wts, n)


THREADS = [1]  # LightGBM's threads, set from --threads


def _fit(cfg: TreeConfig, X, y, sw, seed: int):
    # lightgbm: an optional dependency (requirements-analysis.txt), imported only to fit
    import lightgbm as lgb  # lightgbm: optional (requirements-analysis.txt)

    params = {"objective": "regression", "num_leaves": cfg.max_leaf_nodes,
              "learning_rate": cfg.learning_rate, "min_data_in_leaf": cfg.min_samples_leaf,
              "num_threads": THREADS[0], "seed": seed, "deterministic": True,
              "force_row_wise": True, "verbose": -1}
    return lgb.train(params, lgb.Dataset(np.ascontiguousarray(X), y, weight=sw),
                     num_boost_round=cfg.max_iter)


def _advantage(model, X) -> np.ndarray:
    n, s, f = X.shape
    return model.predict(X.reshape(-1, f)).reshape(n, s)


class ContinuationPolicy:
    """Stop once the fitted advantage of continuing is at most tau; one (model, tau) per w. It
    reads only what a deployed policy has: the costs so far and the episode's context."""

    name = "continuation_gbt"

    def __init__(self, per_w: dict):
        self.per_w = {float(w): v for w, v in per_w.items()}

    def stop_steps(self, costs, contexts) -> np.ndarray:
        w = float(contexts[0].w)
        model, tau = self.per_w[min(self.per_w, key=lambda x: abs(x - w))]
        lv = levels_of(costs, contexts)
        c0 = contexts[0]
        X = past_features(lv, [gain_ratio(c) for c in contexts],
                          [c.predicted_optimum for c in contexts], c0.levels, c0.steps)
        return first_stop(_advantage(model, X) <= tau)


def iterate(fit, Xf, val, Xv, w: float, cfg: TreeConfig, rounds: int, seed: int, rng):
    """Approximate policy iteration on ``fit``; each round's (model, tau) with tau chosen by mean
    utility on ``val``. Returns [(val_utility, round, tau, model)]."""
    Uf, Uv = fit.utilities(w), val.utilities(w)
    n, T = len(fit), fit.steps
    s0 = int(np.argmax(Uf.mean(axis=0)))  # round 0: the best fixed time of the fitting set
    stop = fixed_stop(n, T, s0)
    r, c, sw = _rows(n, T, rng)
    out = []
    for k in range(1, rounds + 1):
        A = follow_values(Uf, stop) - Uf
        model = _fit(cfg, Xf[r, c], A[r, c], sw, seed + k)
        av = _advantage(model, Xv)
        scores = [(float(Uv[np.arange(len(val)), first_stop(av <= tau)].mean()), tau)
                  for tau in TAUS]
        u, tau = max(scores)
        out.append((u, k, tau, model))
        if k < rounds:
            stop = _advantage(model, Xf) <= tau
            stop[:, -1] = True
    return out


def tune(fit, val, w: float, grid, rounds: int, seed: int) -> dict:
    """The best (config, round, tau) by validation utility, with the whole search recorded."""
    Xf, Xv = data_features(fit), data_features(val)
    best, record = None, []
    for cfg in grid:
        rng = np.random.default_rng(seed)
        for u, k, tau, model in iterate(fit, Xf, val, Xv, w, cfg, rounds, seed, rng):
            record.append({"config": cfg.__dict__, "round": k, "tau": tau, "val_utility": u})
            if best is None or u > best["val_utility"]:
                best = {"config": cfg, "round": k, "tau": tau, "val_utility": u,
                        "model": model}
    best["search"] = record
    return best


# ------------------------------------------------------------------------- references
class PrecomputedStops:
    """Stop steps computed elsewhere for exactly these profiles (a reference, not a policy)."""

    def __init__(self, name: str, per_w: dict, n: int):
        self.name, self.per_w, self.n = name, {str(w): s for w, s in per_w.items()}, n

    def stop_steps(self, costs, contexts) -> np.ndarray:
        if len(costs) != self.n:
            raise ValueError(f"{self.name}: made for {self.n} profiles, asked for {len(costs)}")
        return self.per_w[str(float(contexts[0].w))]


def workspace_fixed_time_loo(data, w: float) -> np.ndarray:
    """Per run: the step maximising the mean utility of the other runs on its workspace (the
    map known perfectly, the run's own seed not at all). A workspace of one run: every other
    run's mean."""
    U = data.utilities(w)
    _, g = np.unique(data.workspace_id, return_inverse=True)
    k = int(g.max()) + 1
    sums = np.zeros((k, U.shape[1]))
    np.add.at(sums, g, U)
    cnt = np.bincount(g, minlength=k)
    others = sums[g] - U
    loo = np.where((cnt[g] > 1)[:, None], others, U.sum(axis=0) - U)
    return np.argmax(loo, axis=1)


def oracle_gain_split(data, w: float, ft_stop) -> dict:
    """Where the oracle's gain over fixed time comes from: runs whose best stop lies after fixed
    time's ('late') and those before; and its variance decomposition by workspace."""
    U = data.utilities(w)
    idx = np.arange(len(data))
    so = data.oracle_steps(w)
    gain = U[idx, so] - U[idx, ft_stop]
    late = so > ft_stop
    tot = float(gain.sum())
    return {"mean_gain": float(gain.mean()), "late_runs": float(late.mean()),
            "late_share_of_gain": float(gain[late].sum() / tot) if tot > 0 else float("nan"),
            "gain_variance": variance_components(gain, data.workspace_id)}


# ------------------------------------------------------------------------- the study
def seen_through(args, test):
    """The test profiles as the shipped policies see them in Table III: q through the named
    normaliser (the floored CNN), predicted for the held-out workspaces only (their footprint
    routes: about 3 s of one core each, kept in the route store)."""
    ds = ProfileDataset.concat([load_dataset(p) for p in args.data])
    held = held_out_rows(ds)
    wids = set(np.asarray(ds.workspace_id)[held].tolist()) & set(test.workspace_id.tolist())
    norm = load_normaliser(args.normaliser, args.models, robot=dataset_robot(ds))
    probs = {wid: (ds.workspace(wid), tuple(w["start"]), tuple(w["goal"]))
             for wid, w in ds.workspaces.items() if wid in wids}
    fill_routes(norm, probs.values())
    per_ws = {wid: float(norm.predict(*p)) for wid, p in probs.items()}
    pred = np.array([per_ws.get(int(i), np.nan) for i in ds.workspace_id], dtype=float)
    full = profile_set(ds, pred, test.planner)
    seen = full.subset(np.isin(full.workspace_id, list(wids)))
    if not (np.array_equal(seen.costs, test.costs)
            and np.array_equal(seen.workspace_id, test.workspace_id)):
        raise RuntimeError("the normaliser's test profiles are not the ground-truth ones")
    return seen


def study(args, planner: str) -> dict:
    """Every figure of one planner: the ground-truth set trains the learner; the shipped
    policies are scored on the test profiles seen through the normaliser, as in Table III."""
    t0 = time.monotonic()
    data = load_many(args.data, planner=planner, normaliser="ground_truth")
    train, test = data.subset(~data.held_out), data.subset(data.held_out)
    if args.max_workspaces:  # a small run to time the study: the first workspaces of each split
        def cut(d, m):
            keep = np.unique(d.workspace_id)[:m]
            return d.subset(np.isin(d.workspace_id, keep))
        train, test = cut(train, args.max_workspaces), cut(test, max(2, args.max_workspaces // 4))
    test_seen = seen_through(args, test)
    fit, val = train.split_by_workspace(0.2, args.seed)
    _log(f"{planner}: {len(train)} training profiles ({len(fit)} fit, {len(val)} validation), "
         f"{len(test)} test; loaded in {time.monotonic() - t0:.0f} s")
    pdir = os.path.join(args.models, "policies")
    shipped = {m: load_policy_for(pdir, m, planner)
               for m in ("fixed_time", "best_fixed_time", "dos")}
    out = {"test_profiles": len(test), "test_workspaces": int(len(np.unique(test.workspace_id))),
           "fit_profiles": len(fit), "fit_workspaces": int(len(np.unique(fit.workspace_id))),
           "validation_profiles": len(val),
           "validation_workspaces": int(len(np.unique(val.workspace_id))),
           "variance": {}, "oracle_gain": {}, "tuning": {}, "learning_curve": {}}
    for w in WS:
        so = test.oracle_steps(w).astype(float)
        vc = variance_components(so, test.workspace_id)
        vc["within_share_ci95"] = within_share_ci(so, test.workspace_id, seed=args.seed)
        out["variance"][str(w)] = vc
        ft = shipped["fixed_time"].stop_steps(test.costs, test.contexts(w))
        out["oracle_gain"][str(w)] = oracle_gain_split(test, w, ft)
    # the validated learner, its learning curve and the in-sample reference
    chosen, curve, insample = {}, {}, {}
    order = np.random.default_rng(args.seed).permutation(np.unique(fit.workspace_id))
    for w in WS:
        tw = time.monotonic()
        best = tune(fit, val, w, GRID, args.rounds, args.seed)
        chosen[w] = (best["model"], best["tau"])
        out["tuning"][str(w)] = {"config": best["config"].__dict__, "round": best["round"],
                                 "tau": best["tau"], "val_utility": best["val_utility"],
                                 "search": best["search"]}
        for frac in args.fractions:
            sub = fit.subset(np.isin(fit.workspace_id,
                                     order[:max(2, int(round(frac * len(order))))]))
            b = tune(sub, val, w, (best["config"],), args.rounds, args.seed)
            curve.setdefault(frac, {})[w] = (b["model"], b["tau"])
            out["learning_curve"].setdefault(f"{frac:g}", {})[str(w)] = {
                "fit_workspaces": int(len(np.unique(sub.workspace_id))),
                "fit_profiles": len(sub), "round": b["round"], "tau": b["tau"]}
        b = tune(test, test, w, GRID, args.rounds, args.seed)
        insample[w] = (b["model"], b["tau"])
        out["tuning"][str(w)]["in_sample"] = {"config": b["config"].__dict__,
                                              "round": b["round"], "tau": b["tau"]}
        _log(f"{planner} w={w}: learner {best['config']} round {best['round']} "
             f"tau {best['tau']}; {time.monotonic() - tw:.0f} s")
    # Table III's view: the shipped policies and the learner see q through the normaliser
    pols = {**shipped, "gbt/cnn": ContinuationPolicy(chosen)}
    cells = evaluate(pols, test_seen, WS)
    # the learner's own view: the true optimum, as it was fitted (an advantage over a deployed
    # policy); oracle and fixed time are the same utilities, so G is on the same scale
    gt = {"fixed_time": shipped["fixed_time"], "best_fixed_time": shipped["best_fixed_time"],
          "gbt": ContinuationPolicy(chosen), "gbt@test": ContinuationPolicy(insample),
          "workspace_fixed_time@loo": PrecomputedStops(
              "workspace_fixed_time@loo", {w: workspace_fixed_time_loo(test, w) for w in WS},
              len(test))}
    for frac, per_w in curve.items():
        gt[f"gbt@{frac:g}"] = ContinuationPolicy(per_w)
    cells_gt = evaluate(gt, test, WS)
    for w in cells:
        for name, row in cells_gt[w].items():
            cells[w].setdefault(name, row)
    out["cells"] = cells
    out["seconds"] = round(time.monotonic() - t0, 1)
    _log(f"{planner}: done in {out['seconds']:.0f} s")
    return out


COLUMNS = ("best_fixed_time", "dos", "gbt/cnn", "gbt", "gbt@test", "workspace_fixed_time@loo")


def markdown(res: dict, fractions) -> str:
    L = ["# Why learned stopping gains little over fixed time", "",
         f"`{res['command']}` ({res['machine']}, {res['date']}, {res['seconds']:.0f} s).", "",
         "## The oracle's stop step: variance within workspaces (between seeds) and between", "",
         "| planner | w | mean oracle stop step | within share [95%] | between share | "
         "SSW / SST | oracle gain over fixed time | its within share | share of that gain "
         "from runs whose best stop is after fixed time's (runs) |",
         "|---|---|---|---|---|---|---|---|---|"]
    for pl, r in res["results"].items():
        for w, v in r["variance"].items():
            g = r["oracle_gain"][w]
            ci = v["within_share_ci95"]
            L.append(f"| {pl} | {w} | {v['mean']:.1f} | {v['within_share']:.2f} "
                     f"[{ci[0]:.2f}, {ci[1]:.2f}] | {v['between_share']:.2f} | "
                     f"{v['ss_within_share']:.2f} | {g['mean_gain']:.3f} | "
                     f"{g['gain_variance']['within_share']:.2f} | "
                     f"{g['late_share_of_gain']:.2f} ({g['late_runs']:.2f}) |")
    L += ["", "## G against the shipped fixed time, held-out test split", "",
          "| planner | w | " + " | ".join(COLUMNS) + " |", "|---|---|" + "---|" * len(COLUMNS)]
    cells = {pl: r["cells"] for pl, r in res["results"].items()}
    for pl, per_w in cells.items():
        for w, rows in per_w.items():
            L.append(f"| {pl} | {w} | " + " | ".join(
                _g(rows[c]) for c in COLUMNS) + " |")
    L.append("| **mean G** | | " + " | ".join(
        f"**{res['summary'][c]['mean_G_fixed_time']:.3f}**" for c in COLUMNS) + " |")
    L += ["", "Each cell: G [95% bootstrap interval over test workspaces].", "",
          "## Learning curve of the learner (mean G over the 12 cells)", "",
          "| share of the fitting workspaces | workspaces per planner | mean G | mean U |",
          "|---|---|---|---|"]
    for frac in list(fractions) + [1.0]:
        col = "gbt" if frac == 1.0 else f"gbt@{frac:g}"
        n = sorted({r["fit_workspaces"] if frac == 1.0 else
                    r["learning_curve"][f"{frac:g}"]["0.8"]["fit_workspaces"]
                    for r in res["results"].values()})
        L.append(f"| {frac:g} | {'-'.join(map(str, n))} | "
                 f"{res['summary'][col]['mean_G_fixed_time']:.3f} | "
                 f"{res['mean_U'][col]:.4f} |")
    return "\n".join(L) + "\n"


def _g(r) -> str:
    g, ci = r["G_fixed_time"], r.get("G_fixed_time_ci95") or [None, None]
    if g is None or not np.isfinite(g):
        return "n/a"
    if None in ci:
        return f"{g:.2f}"
    return f"{g:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+", default=[f"data/published/{e}" for e in ENVS],
                   help="dataset directories (default: Table III's five)")
    p.add_argument("--models", default="models",
                   help="the shipped models (policies/, normaliser/)")
    p.add_argument("--normaliser", default="cnn",
                   help="the optimum the shipped policies see (Table III: cnn)")
    p.add_argument("--planner", nargs="+", default=["RRTstar", "PRMstar", "LazyPRMstar"])
    p.add_argument("--fractions", nargs="*", type=float, default=[0.25, 0.5],
                   help="shares of the fitting workspaces for the learning curve (1 is the "
                        "validated learner itself)")
    p.add_argument("--rounds", type=int, default=3, help="policy-iteration rounds to try")
    p.add_argument("--max-workspaces", type=int, default=0,
                   help="keep only this many training workspaces (a quarter as many test ones): "
                        "a small run to time the study")
    p.add_argument("--seed", type=int, default=2021)
    p.add_argument("--threads", type=int, default=1, help="threads of the trees")
    p.add_argument("--out", default="reports/stopping_analysis", help="writes OUT.json and OUT.md")
    p.add_argument("--resume", action="store_true",
                   help="take each planner whose OUT.part-PLANNER.json exists from that file")
    args = p.parse_args(argv)
    for f in args.fractions:
        if not 0 < f < 1:
            raise ValueError(f"--fractions: each share must lie strictly between 0 and 1, got {f}")
    try:  # lightgbm: an optional dependency (requirements-analysis.txt), checked up front
        import lightgbm  # lightgbm: optional (requirements-analysis.txt)
    except ImportError as exc:
        raise SystemExit(f"stopping_analysis: {exc}; install the analysis dependencies: "
                         ".venv/bin/pip install -r requirements-analysis.txt") from exc
    THREADS[0] = max(1, args.threads)
    t0 = time.monotonic()
    results = {}
    for pl in args.planner:  # one part file per planner: a rerun with --resume skips it
        part = f"{args.out}.part-{pl}.json"
        if args.resume and os.path.exists(part):
            with open(part, encoding="utf-8") as f:
                results[pl] = json.load(f)
            _log(f"{pl}: read from {part}")
            continue
        results[pl] = finite(json.loads(json.dumps(study(args, pl), default=float)))
        os.makedirs(os.path.dirname(os.path.abspath(part)), exist_ok=True)
        with open(part, "w", encoding="utf-8") as f:
            json.dump(results[pl], f, allow_nan=False)
    cells = {pl: r["cells"] for pl, r in results.items()}
    cols = list(COLUMNS) + [f"gbt@{f:g}" for f in args.fractions]
    summary = {c: summarise(cells, c) for c in cols + ["fixed_time"]}
    mean_u = {c: float(np.mean([rows[c]["mean"] for per_w in cells.values()
                                for rows in per_w.values()])) for c in cols + ["fixed_time",
                                                                               "oracle"]}
    res = {"command": " ".join([".venv/bin/python -m metareason_ros.offline.studies.stopping"]
                               + (sys.argv[1:] if argv is None else list(argv))),
           "machine": f"{os.cpu_count()}-core {platform.machine()} VM",
           "date": time.strftime("%Y-%m-%d"), "seconds": round(time.monotonic() - t0, 1),
           "lightgbm": lightgbm.__version__,
           "features": list(FEATURES), "grid": [c.__dict__ for c in GRID], "taus": list(TAUS),
           "results": results, "summary": summary, "mean_U": mean_u}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out + ".json", "w", encoding="utf-8") as f:
        json.dump(finite(res), f, indent=1, default=float, allow_nan=False)
    md = markdown(res, args.fractions)
    with open(args.out + ".md", "w", encoding="utf-8") as f:
        f.write(md)
    for pl in args.planner:  # the whole report is written: the parts are no longer needed
        part = f"{args.out}.part-{pl}.json"
        if os.path.exists(part):
            os.remove(part)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
