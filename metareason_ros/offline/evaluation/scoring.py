"""The paper's evaluation protocol (Table III), plus the gap closed against two baselines.

- Split by workspace: training and test share no workspace. The test set is the held-out
  problems of ``datasets.is_held_out`` (a content hash, the same split train uses).
- A policy observes q computed with the normaliser under test (``ProfileSet.predicted``) and only
  samples up to the current step (``reset``/``decide``, or the batched ``stop_steps`` that the
  tests check against them).
- Every utility is scored with the run's scoring optimum (``ProfileSet.optimum``:
  ``datasets.scoring_optimum``, the references and the other runs' final costs, leave-one-out).
- Per planner and w: mean utility over the test profiles, its 95% confidence interval
  (1.96 standard errors, clustered by workspace: the runs on one map are correlated, so they
  are not counted as independent samples) and G = (U_method - U_baseline) / (U_oracle -
  U_baseline) on the means, against the paper's fixed time and against the best fixed time,
  with a 95% interval for G from a bootstrap over the test workspaces.
- "Below fixed time beyond the CI" is the paired test: the difference to fixed time on the same
  profiles, with its clustered 95% interval, lies wholly below zero.
"""
from __future__ import annotations

import math
import time

import numpy as np

from metareason_ros.offline.training.profilesets import ProfileSet
from metareason_ros.core.policies.simple import BestFixedTimePolicy, OraclePolicy
from metareason_ros.core.policies.model_based import FEATURE_SETS, TransitionModel


def stops_of(policy, data: ProfileSet, w: float) -> np.ndarray:
    if isinstance(policy, OraclePolicy):
        lv = np.rint(data.q_true * data.levels).astype(np.int64)
        return policy.stop_steps(data.costs, data.contexts(w), levels_true=lv)
    return policy.stop_steps(data.costs, data.contexts(w))


def utilities_of(policy, data: ProfileSet, w: float) -> np.ndarray:
    """Per-profile true utility of the policy's stop, (N,)."""
    if not len(data):
        return np.zeros(0)
    s = stops_of(policy, data, w)
    return data.utilities(w)[np.arange(len(data)), s]


def policy_utility(policy, data: ProfileSet, w: float) -> float:
    u = utilities_of(policy, data, w)
    return float(u.mean()) if len(u) else float("nan")


def mean_utilities(data: ProfileSet, w: float) -> dict:
    """In-sample references on ``data``: oracle and the best fixed time fitted on it."""
    U = data.utilities(w)
    return {"oracle": float(U[np.arange(len(U)), data.oracle_steps(w)].mean()),
            "best_fixed_time": float(U.mean(axis=0).max())}


def ci95(u, groups=None) -> float:
    """Half-width of the 95% interval of the mean of ``u``: 1.96 standard errors, clustered by
    ``groups`` (e.g. workspace ids) when given; with one sample per group it is the usual
    1.96 s / sqrt(n). With a single group the clustered error is undefined: the per-sample one
    is returned (tiny test sets only; it understates the spread between workspaces)."""
    u = np.asarray(u, dtype=float)
    if len(u) < 2:
        return float("nan")
    if groups is not None:
        g, k = _clusters(groups)
        if k >= 2:
            r = np.bincount(g, weights=u - u.mean(), minlength=k)  # residual sum per cluster
            return float(1.96 * math.sqrt(k / (k - 1) * float(r @ r)) / len(u))
    return float(1.96 * u.std(ddof=1) / math.sqrt(len(u)))


def _clusters(groups):
    """(cluster index 0..k-1 per sample, k) of a group label per sample."""
    _, g = np.unique(np.asarray(groups), return_inverse=True)
    return g, (int(g.max()) + 1 if len(g) else 0)


def gap_closed_ci(u_method, u_base, u_oracle, groups, n_boot: int = 2000,
                  seed: int = 0) -> list:
    """95% percentile interval of G, resampling whole workspaces (``groups``) with
    replacement: per-workspace sums of the three utilities, so it is one matrix product."""
    g, k = _clusters(groups)
    if k < 2:
        return [float("nan"), float("nan")]
    sums = np.stack([np.bincount(g, weights=np.asarray(u, float), minlength=k)
                     for u in (u_method, u_base, u_oracle)], 1)  # (k, 3)
    counts = np.bincount(g, minlength=k).astype(float)
    rng = np.random.default_rng(seed)
    w = rng.multinomial(k, np.full(k, 1.0 / k), size=n_boot).astype(float)  # (B, k) draws
    m = (w @ sums) / (w @ counts)[:, None]
    d = m[:, 2] - m[:, 1]
    ok = np.abs(d) > 1e-12
    if not ok.any():
        return [float("nan"), float("nan")]
    gb = (m[ok, 0] - m[ok, 1]) / d[ok]
    lo, hi = np.percentile(gb, [2.5, 97.5])
    return [float(lo), float(hi)]


def gap_closed(u_method: float, u_base: float, u_oracle: float) -> float:
    d = u_oracle - u_base
    if not abs(d) > 1e-12:
        return float("nan")
    return float((u_method - u_base) / d)


def evaluate(policies: dict, test: ProfileSet, ws, fixed_time: str = "fixed_time",
             best_fixed_time: str = "best_fixed_time") -> dict:
    """{w: {method: {mean, ci, n, G_fixed_time, G_best_fixed_time, mean_stop_step}}}.

    ``policies`` maps names to policies trained on other workspaces; the oracle is added. The
    two baselines are looked up by name; a missing best fixed time is fitted... never on the
    test set: G against it is left out instead.
    """
    pols = {"oracle": OraclePolicy(), **policies}
    groups = test.workspace_id
    n_workspaces = int(len(np.unique(groups)))
    out = {}
    for w in ws:
        rows = {}
        for name, pol in pols.items():
            s = stops_of(pol, test, w)
            u = test.utilities(w)[np.arange(len(test)), s]
            rows[name] = {"mean": float(u.mean()), "ci": ci95(u, groups), "n": int(len(u)),
                          "workspaces": n_workspaces,
                          "mean_stop_step": float(s.mean()), "_u": u}
        uo = rows["oracle"]["mean"]
        if fixed_time in rows:
            # the room a stopping rule has here: the oracle's paired gain over fixed time; a cell
            # whose interval reaches 0 has no gain to close beyond noise (G there is noise)
            gain = rows["oracle"]["_u"] - rows[fixed_time]["_u"]
            rows["oracle"]["gain_fixed_time"] = float(gain.mean())
            rows["oracle"]["gain_fixed_time_ci"] = ci95(gain, groups)
        for name, r in rows.items():
            for base, key in ((fixed_time, "G_fixed_time"), (best_fixed_time,
                                                              "G_best_fixed_time")):
                r[key] = gap_closed(r["mean"], rows[base]["mean"], uo) if base in rows \
                    else float("nan")
            # paired comparison with the fixed-time baseline: difference and its 95% CI
            if fixed_time in rows:
                d = r["_u"] - rows[fixed_time]["_u"]
                r["diff_fixed_time"] = float(d.mean())
                r["diff_fixed_time_ci"] = ci95(d, groups)
                r["G_fixed_time_ci95"] = gap_closed_ci(r["_u"], rows[fixed_time]["_u"],
                                                       rows["oracle"]["_u"], groups)
        for r in rows.values():
            r.pop("_u")
        out[str(w)] = rows
    return out


def summarise(results_by_planner: dict, method: str) -> dict:
    """Mean G over all (planner, w) cells for one method, and the cells below fixed time by more
    than their CI (the issue's acceptance test)."""
    gs, gb, bad, clear = [], [], [], []
    for planner, res in results_by_planner.items():
        for w, rows in res.items():
            if method not in rows:
                continue
            r = rows[method]
            gs.append(r["G_fixed_time"])
            gb.append(r["G_best_fixed_time"])
            if _below_fixed_time(r, rows.get("fixed_time")):
                bad.append(f"{planner} w={w}")
            o = rows.get("oracle", {})
            if o.get("gain_fixed_time", 0.0) - o.get("gain_fixed_time_ci", np.inf) > 0:
                clear.append(r["G_fixed_time"])
    return {"method": method, "cells": len(gs), "mean_G_fixed_time": _nanmean(gs),
            "mean_G_best_fixed_time": _nanmean(gb), "cells_below_fixed_time": bad,
            "clear_cells": len(clear), "mean_G_fixed_time_clear_cells": _nanmean(clear)}


def _below_fixed_time(r: dict, ft: dict | None) -> bool:
    """Worse than fixed time beyond the noise: the paired difference's 95% interval (clustered
    by workspace) lies below zero. Reports without the paired figures: the method's own CI."""
    if ft is None:
        return False
    if "diff_fixed_time" in r and np.isfinite(r.get("diff_fixed_time_ci", np.nan)):
        return r["diff_fixed_time"] + r["diff_fixed_time_ci"] < 0
    return r["mean"] < ft["mean"] - r["ci"]


def _nanmean(x):
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else float("nan")


def markdown_table(results_by_planner: dict, methods=None) -> str:
    """Table III-like: per planner and w, mean utility +- CI and G per method."""
    lines = []
    for planner, res in results_by_planner.items():
        ws = list(res)
        names = methods or list(next(iter(res.values())).keys())
        lines.append(f"### {planner}")
        lines.append("")
        lines.append("| w | " + " | ".join(names) + " |")
        lines.append("|---|" + "---|" * len(names))
        for w in ws:
            cells = []
            for n in names:
                r = res[w].get(n)
                if r is None:
                    cells.append("")
                    continue
                g = r["G_fixed_time"]
                gb = r["G_best_fixed_time"]
                gtxt = "" if n == "oracle" else (
                    f" (G {_fmt(g)} / {_fmt(gb)})")
                cells.append(f"{r['mean']:.3f} ± {r['ci']:.3f}{gtxt}")
            lines.append(f"| {w} | " + " | ".join(cells) + " |")
        lines.append("")
    lines.append("Mean utility ± 95% CI (clustered by workspace) over the test profiles, scored "
                 "with the scoring optimum (the references and the other runs' final costs on "
                 "the workspace, leave-one-out); G = gap closed vs the paper's fixed time / vs "
                 "the best fixed time.")
    return "\n".join(lines)


def _fmt(x):
    return "n/a" if not np.isfinite(x) else f"{x:.2f}"


def cross_validate(train_fn, data: ProfileSet, ws, folds: int = 5, seed: int = 0) -> dict:
    """For small datasets: k folds by workspace; ``train_fn(train) -> {name: policy}``.

    Each fold's test workspaces are unseen by its policies; per-profile utilities of all folds
    are pooled, then scored as in :func:`evaluate`.
    """
    ws_ids = np.unique(data.workspace_id)
    rng = np.random.default_rng(seed)
    rng.shuffle(ws_ids)
    parts = np.array_split(ws_ids, folds)
    pooled, wids = {}, {}
    for part in parts:
        test_mask = np.isin(data.workspace_id, part)
        train, test = data.subset(~test_mask), data.subset(test_mask)
        pols = {"oracle": OraclePolicy(), **train_fn(train)}
        for w in ws:
            for name, pol in pols.items():
                u = utilities_of(pol, test, w)
                pooled.setdefault(str(w), {}).setdefault(name, []).append(u)
                wids.setdefault(str(w), {}).setdefault(name, []).append(test.workspace_id)
    groups = {w: {n: np.concatenate(v) for n, v in rows.items()} for w, rows in wids.items()}
    out = {}
    for w, rows in pooled.items():
        res = {n: np.concatenate(v) for n, v in rows.items()}
        uo = res["oracle"].mean()
        out[w] = {}
        for n, u in res.items():
            r = {"mean": float(u.mean()), "ci": ci95(u, groups[w][n]), "n": int(len(u))}
            for base, key in (("fixed_time", "G_fixed_time"),
                              ("best_fixed_time", "G_best_fixed_time")):
                r[key] = gap_closed(r["mean"], res[base].mean(), uo) if base in res \
                    else float("nan")
            out[w][n] = r
    return out


def feature_set_table(train: ProfileSet, test: ProfileSet, alphas=None, val_fraction=0.2,
                      seed: int = 0, feature_sets=None) -> list:
    """Table II: per feature set, the held-out NLL (the paper's equation, summed and per
    transition) with alpha chosen by validation NLL inside the training set, the number of
    feature combinations seen and the estimation time on the training set."""
    alphas = alphas or (1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001)
    fit, val = train.split_by_workspace(val_fraction, seed) if len(
        np.unique(train.workspace_id)) > 1 else (train, train)
    rows = []
    for name, feats in (feature_sets or FEATURE_SETS).items():
        m = TransitionModel.estimate(fit.levels_seen, feats, fit.steps, fit.levels)
        a = min(alphas, key=lambda a: m.nll(val.levels_seen, a)["nll_mean"])
        t0 = time.perf_counter()
        full = TransitionModel.estimate(train.levels_seen, feats, train.steps, train.levels)
        est = time.perf_counter() - t0
        nll = full.nll(test.levels_seen, a) if len(test) else {"nll_sum": float("nan"),
                                                               "nll_mean": float("nan"),
                                                               "transitions": 0}
        rows.append({"features": name, "alpha": a, "nll_sum": nll["nll_sum"],
                     "nll_mean": nll["nll_mean"], "transitions": nll["transitions"],
                     "combinations": int(len(full.keys)), "estimate_s": est})
    return rows


def markdown_table2(rows_by_planner: dict) -> str:
    lines = []
    for planner, rows in rows_by_planner.items():
        lines += [f"### {planner}", "", "| features | held-out NLL (sum) | NLL per transition | "
                  "alpha | combinations seen | estimation time (s) |", "|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['features']} | {r['nll_sum']:.1f} | {r['nll_mean']:.4f} | "
                         f"{r['alpha']} | {r['combinations']} | {r['estimate_s']:.3f} |")
        lines.append("")
    return "\n".join(lines)


def plot_utilities(results_by_planner: dict, path: str, methods=None) -> str:
    """Mean utility per method and w with 95% CI error bars, one panel per planner."""
    import matplotlib  # matplotlib: ~0.55 s with pyplot, only when plotting

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: ~0.55 s with pyplot, only when plotting

    planners = list(results_by_planner)
    fig, axes = plt.subplots(1, len(planners), figsize=(6.5 * len(planners), 4.2), squeeze=False)
    for ax, planner in zip(axes[0], planners):
        res = results_by_planner[planner]
        ws = list(res)
        names = methods or list(next(iter(res.values())))
        width = 0.8 / len(names)
        for j, n in enumerate(names):
            m = [res[w][n]["mean"] if n in res[w] else np.nan for w in ws]
            c = [res[w][n]["ci"] if n in res[w] else np.nan for w in ws]
            ax.bar(np.arange(len(ws)) + (j - len(names) / 2 + 0.5) * width, m, width, yerr=c,
                   label=n, capsize=2, color=plt.cm.tab20(j % 20))
        ax.set_xticks(np.arange(len(ws)))
        ax.set_xticklabels([f"w={w}" for w in ws])
        ax.set_ylabel("mean utility (held-out)")
        ax.set_title(planner)
        ax.axhline(0, color="k", lw=0.5)
    axes[0][-1].legend(fontsize=7, ncol=2, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["feature_set_table", "markdown_table2", "plot_utilities", "evaluate",
           "cross_validate", "markdown_table", "summarise", "policy_utility",
           "utilities_of", "mean_utilities", "ci95", "gap_closed", "gap_closed_ci",
           "BestFixedTimePolicy"]
