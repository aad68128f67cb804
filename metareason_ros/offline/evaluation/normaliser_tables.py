"""The paper's Tables I and II for every normaliser (`metareason evaluate-normaliser`).

Table I: accuracy = 100 (1 - mean |predicted - optimal| / optimal) per distribution on the
held-out problems (``datasets.is_held_out``, the split training used). Table II: mean predicted
length, and the mean utility (95% CI) the model-based policy reaches on held-out RRT* profiles
when it is told each normaliser's prediction (scored, as always, with the reference optimum).
"""
from __future__ import annotations

import numpy as np

from metareason_ros.core.modelfiles import manifest_path
from metareason_ros.core.normalise.cnn import CNNNormaliser
from metareason_ros.core.normalise.named import check_robot, load_normaliser
from metareason_ros.core.normalise.normalisers import GroundTruth, fill_routes
from metareason_ros.core.policies import load_policy_for
from metareason_ros.offline.evaluation.scoring import ci95, utilities_of
from metareason_ros.offline.generation.datasets import common_robot, is_held_out, load_dataset
from metareason_ros.offline.training.cnn_training import accuracy
from metareason_ros.offline.training.profilesets import from_dataset


def _normaliser(name: str, models: str, optima: dict, robot=None):
    if name == "ground_truth":
        return GroundTruth(optima)
    if name.startswith("cnn:"):
        return check_robot(CNNNormaliser.load(name[4:]), robot, name[4:])
    return load_normaliser(name, models, robot=robot)


def _problems(datasets, everything: bool):
    out = []  # (dataset index, workspace id, workspace, start, goal, optimum, distribution)
    for d, ds in enumerate(datasets):
        for wid, row in sorted(ds.workspaces.items()):
            if not np.isfinite(row["best_known_optimum"]):
                continue
            ws = ds.workspace(wid)
            if everything or is_held_out(ws, row["start"], row["goal"]):
                out.append((d, wid, ws, tuple(row["start"]), tuple(row["goal"]),
                            float(row["best_known_optimum"]), row["distribution"]))
    return out


def table_one(problems, normalisers: dict, progress: bool = True) -> dict:
    """Per normaliser: predictions (per problem) and accuracy per distribution (their speed is
    `metareason bench normaliser`'s: here the footprint routes come from a memo filled first)."""
    opt = np.array([p[5] for p in problems])
    dist = np.array([p[6] for p in problems])
    result = {}
    for name, norm in normalisers.items():
        floor = getattr(norm, "floor", None)
        if floor is not None:  # the net and its floor apart: how often the floor decides
            net = np.array([norm.predict_net(p[2], p[3], p[4]) for p in problems])
            low = np.array([floor.predict(p[2], p[3], p[4]) for p in problems])
            pred = np.maximum(net, low)
        else:
            pred = np.array([norm.predict(p[2], p[3], p[4]) for p in problems])
        per = {d: {"accuracy": accuracy(pred[dist == d], opt[dist == d]),
                   "mean_predicted": float(pred[dist == d].mean()),
                   "mean_optimal": float(opt[dist == d].mean()), "n": int((dist == d).sum())}
               for d in sorted(set(dist.tolist()))}
        if floor is not None:
            for d in per:
                per[d]["floor_binds"] = int((low[dist == d] > net[dist == d]).sum())
        result[name] = {"predicted": pred.tolist(), "per_distribution": per,
                        "accuracy_all": accuracy(pred, opt)}
        if progress:
            print(f"  {name}: accuracy {result[name]['accuracy_all']:.2f}%", flush=True)
    return result


def table_two(datasets, problems, t1: dict, models: str, planner: str, method: str, ws) -> dict:
    """Utility (mean, CI) of ``method`` on held-out ``planner`` profiles per normaliser."""
    out, skipped = {}, []
    for d, ds in enumerate(datasets):
        ids = {p[1]: i for i, p in enumerate(problems) if p[0] == d}
        if not ids:
            continue
        mask = np.isin(ds.workspace_id, sorted(ids)) & (ds.planner.astype(str) == planner)
        if not mask.any():
            continue
        sub = ds.subset(mask)
        dist = problems[next(iter(ids.values()))][6]
        for name, res in t1.items():
            if name == "ground_truth":  # each run told its own scoring optimum (leave-one-out)
                data = from_dataset(sub, predicted=None, planner=planner)
            else:
                pred = np.array([res["predicted"][ids[int(w)]] for w in sub.workspace_id])
                data = from_dataset(sub, predicted=pred, planner=planner)
            for w in ws:
                policy = load_policy_for(models, method, planner, w)
                try:
                    u = utilities_of(policy, data, w)
                except ValueError as exc:  # e.g. label-only data recorded at another T
                    skipped.append(f"{dist}: {exc}")
                    break
                out.setdefault(dist, {}).setdefault(name, {})[f"{w:g}"] = {
                    "mean": float(u.mean()), "ci95": ci95(u, data.workspace_id),
                    "n": int(len(u))}
    if skipped:
        out["_skipped"] = sorted(set(skipped))
    return out


def markdown(t1: dict, t2: dict, ws, everything: bool = False) -> str:
    names = list(t1)
    dists = sorted({d for r in t1.values() for d in r["per_distribution"]})
    which = "every problem (--all)" if everything else "held-out problems"
    lines = [f"### Table I: normaliser accuracy (%) on {which}", "",
             "| distribution | n | " + " | ".join(names) + " |",
             "|---|---|" + "---|" * len(names)]
    for d in dists:
        n = t1[names[0]]["per_distribution"][d]["n"]
        lines.append(f"| {d} | {n} | " + " | ".join(
            f"{t1[m]['per_distribution'][d]['accuracy']:.2f}" for m in names) + " |")
    floored = [m for m in names if "floor_binds" in next(iter(t1[m]["per_distribution"].values()))]
    for m in floored:
        lines += ["", f"{m}: problems where the floor (footprint geodesic) is above the net's "
                  "prediction and decides: " + ", ".join(
                      f"{d} {t1[m]['per_distribution'][d]['floor_binds']}" for d in dists)]
    lines += ["", "### Table II: mean predicted length (m) and utility of the policy per "
              "normaliser", "", "| distribution | normaliser | mean predicted | "
              + " | ".join(f"U (w={w:g})" for w in ws) + " |",
              "|---|---|---|" + "---|" * len(ws)]
    for d in dists:
        for m in names:
            row = t2.get(d, {}).get(m, {})
            if not row:
                continue
            cells = [f"{row[f'{w:g}']['mean']:.3f} ± {row[f'{w:g}']['ci95']:.3f}"
                     if f"{w:g}" in row else "n/a" for w in ws]
            lines.append(f"| {d} | {m} | {t1[m]['per_distribution'][d]['mean_predicted']:.1f} | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_predictions(t1: dict, problems, path: str) -> None:
    """Predicted against optimal length, one panel per normaliser, written to ``path``."""
    import matplotlib  # matplotlib: ~0.55 s with pyplot, only when plotting

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: ~0.55 s with pyplot, only when plotting

    opt = np.array([p[5] for p in problems])
    fig, axes = plt.subplots(1, len(t1), figsize=(3.2 * len(t1), 3.2), squeeze=False)
    lo, hi = 0.9 * opt.min(), 1.1 * max(opt.max(), max(max(r["predicted"]) for r in t1.values()))
    for ax, (name, r) in zip(axes[0], t1.items()):
        ax.scatter(opt, r["predicted"], s=8, alpha=0.7)
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_title(f"{name}\n{r['accuracy_all']:.2f}%", fontsize=9)
        ax.set_xlabel("optimal (m)")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
    axes[0][0].set_ylabel("predicted (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def evaluate_normalisers(data_dirs, models: str, names, ws, planner="RRTstar",
                         method="model_based", everything=False, progress=True) -> dict:
    """Tables I and II of ``names`` on the held-out problems of ``data_dirs`` (``everything``:
    on all of them), with the problems themselves under ``_problems`` (for the plot)."""
    datasets = []
    for d in data_dirs:
        try:
            datasets.append(load_dataset(d))
        except ValueError as exc:  # DatasetError: name the option it came from
            raise ValueError(f"--data: {exc}") from exc
    problems = _problems(datasets, everything)
    if not problems:
        raise ValueError("--data: no held-out problem with a reference optimum in these "
                         "datasets (use --all for data no model was trained on)")
    optima = {GroundTruth.key(p[2], p[3], p[4]): p[5] for p in problems}
    robot = common_robot(datasets, data_dirs)  # the normalisers predict this robot's optima
    norms = {n: _normaliser(n, models, optima, robot) for n in names}
    for norm in norms.values():  # the footprint geodesic's C-space maps on every core first
        fill_routes(norm, [(p[2], p[3], p[4]) for p in problems])
    t1 = table_one(problems, norms, progress)
    try:
        t2 = table_two(datasets, problems, t1, models, planner, method, ws)
        t2_note = ""
    except FileNotFoundError as exc:
        t2, t2_note = {}, f"Table II skipped: {exc}"
        if progress:
            print(f"  {t2_note}")
    return {"problems": len(problems), "data": [manifest_path(d) for d in data_dirs],
            "models": manifest_path(models), "planner": planner, "policy": method,
            "w": list(ws), "table_1": t1, "table_2": t2, "note": t2_note,
            "_problems": problems}

