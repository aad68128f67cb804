"""Budget study: does a learned stop gain more (and save more planning time) at longer budgets?

One dataset recorded with improvement events at budget R gives the profiles of every shorter
budget b <= R (``ProfileDataset.at_budget(b, T)``: the same runs, the same T, equal to runs made
with budget b). For each budget, the study builds the training and the held-out test sets exactly
as ``metareason train`` / ``metareason evaluate`` do (``policies.data``: the same rows, the
project-wide held-out split ``datasets.is_held_out``, the same scoring optimum, the same
normaliser), trains every method on the training split (``training.train_method``, in memory)
and scores it on the test split with the paper's protocol (``protocol.evaluate`` and
``protocol.summarise``).

Note: t = step / T is normalised by the budget, so a given w prices a second of planning
(1 - w) / b: the same w is a cheaper time at a longer budget. The scoring optimum is the
dataset's (references and the other runs' final costs at the recorded budget), so q at a
shorter budget is measured against the same optimum.
"""
from __future__ import annotations

import math
import sys
import time
import dataclasses

import numpy as np

from metareason_ros.offline.evaluation.scoring import evaluate, summarise
from metareason_ros.offline.training.policy_training import train_method
from metareason_ros.offline.reports import read_study_json, write_study_files
from metareason_ros.offline.studies.runner import (StageProgress, check_ws, dataset_records,
                                                   load_datasets, run_record, run_stages)
from metareason_ros.offline.generation.datasets import DatasetError, ProfileDataset
from metareason_ros.core.policies.simple import FixedTimePolicy, RandomStopPolicy
from metareason_ros.offline.training.profilesets import planners_in, predicted_optima, profile_set
from metareason_ros.core.policies.registry import METHODS
from metareason_ros.offline.studies.instances import at_instances

DEFAULT_BUDGETS = (1.0, 2.0, 5.0)
DEFAULT_WS = (0.8, 0.6, 0.4, 0.2)
FULL_BUDGET = "full_budget"  # the baseline that plans to the end of the budget (stop at T)


def budget_key(b: float) -> str:
    return f"{float(b):g}"


def check_budgets(parts, dataset_dirs, budgets) -> None:
    """Every budget positive and within every dataset's recorded running time, named errors."""
    if not budgets:
        raise DatasetError("--budgets: give at least one budget")
    for b in budgets:
        if not (isinstance(b, (int, float)) and math.isfinite(b) and b > 0):
            raise DatasetError(f"--budgets: {b!r} is not a positive number of seconds")
        for p, ds in zip(dataset_dirs, parts):
            if b > ds.running_time + 1e-12:
                raise DatasetError(
                    f"--budgets: {b:g} s is above the recorded running time {ds.running_time:g} "
                    f"s of {p} (only shorter budgets can be derived from its events)")


def _derive(parts, dataset_dirs, budget: float, instances: int = 1, max_groups: int = 6,
            seed: int = 0, full=None):
    """The concatenated dataset at ``budget`` (each part at its own T); with ``instances`` k > 1
    the profiles of k instances derived from its runs (``parallel.at_instances``: groups of k
    runs of one workspace and planner, aligned on the time since the request), scored with the
    optimum of the recorded budget (``full``'s final costs), as the single runs are."""
    out = []
    for p, ds in zip(dataset_dirs, parts):
        try:
            out.append(ds.at_budget(budget, ds.steps))
        except DatasetError as exc:
            raise DatasetError(f"--data: {p}: {exc}") from exc
    derived = ProfileDataset.concat(out)
    if instances > 1:
        if full is not None:  # the other runs' final costs at the recorded budget
            derived = dataclasses.replace(derived, final_cost=full.final_cost, ok=full.ok)
        derived = at_instances(derived, instances, max_groups, seed)[0]
    return derived


def _per_row(pred, full, derived):
    """The per-run predictions of ``full`` for the rows of ``derived`` (by workspace)."""
    if pred is None or derived is full:
        return pred
    per_ws = dict(zip(np.asarray(full.workspace_id).tolist(), np.asarray(pred).tolist()))
    return np.array([per_ws.get(int(i), np.nan) for i in derived.workspace_id], dtype=float)


def _cell(rows: dict, test, steps: int, budget: float) -> dict:
    methods = {}
    for name, r in rows.items():
        frac = r["mean_stop_step"] / steps
        methods[name] = {
            "U": r["mean"], "ci": r["ci"], "n": r["n"],
            "G": r["G_fixed_time"], "G_ci": r.get("G_fixed_time_ci95"),
            "G_best_fixed_time": r["G_best_fixed_time"],
            "diff_fixed_time": r.get("diff_fixed_time"),
            "diff_fixed_time_ci": r.get("diff_fixed_time_ci"),
            "mean_stop_step": r["mean_stop_step"],
            "mean_planning_time_s": frac * budget,
            "time_saved_fraction": 1.0 - frac,
        }
    o = rows["oracle"]
    return {"methods": methods,
            "oracle_gap": {"gain_fixed_time": o.get("gain_fixed_time"),
                           "ci": o.get("gain_fixed_time_ci")},
            "mean_q_end": float(test.q_true[:, -1].mean()),
            "test_profiles": len(test),
            "test_workspaces": int(len(np.unique(test.workspace_id)))}


def run_stage(task: dict):
    """One (budget, planner) stage: train every method on ``task["train"]`` and score it on
    ``task["test"]``. Top level and self-contained so a process pool can run it; returns
    (index, evaluate's rows, training seconds per method, wall seconds)."""
    t0 = time.monotonic()
    if task.get("threads"):
        import torch  # torch: ~0.9 s to import, only where a network runs

        torch.set_num_threads(int(task["threads"]))
    train, test, ws = task["train"], task["test"], task["ws"]
    pols, train_s = {}, {}
    for m in task["methods"]:
        pol, info = train_method(m, train, ws, seed=task["seed"],
                                 val_fraction=task["val_fraction"],
                                 progress=bool(task.get("progress")),
                                 **dict(task["method_opts"].get(m, {})))
        pols[m] = pol
        train_s[m] = info["seconds"]
    # the full-budget baseline (stop at T, every w) and random stopping, as evaluate
    pols[FULL_BUDGET] = FixedTimePolicy([0.5], [train.steps], train.steps)
    pols["random"] = RandomStopPolicy(0)
    res = evaluate(pols, test, ws)
    return task["index"], res, train_s, time.monotonic() - t0


def profile_shape(q, jump: float = 0.1, dominant: float = 0.5) -> dict:
    """How a set of profiles improves after the first solution, which is what a learned stop
    can feed on: the paper's high G comes from profiles that make one big jump (a homotopy
    switch) and then plateau, while many small rises at unpredictable steps leave little
    between fixed time and the oracle. ``q``: (N, T + 1) normalised quality. A profile has
    *one dominant jump* when its largest one-step rise is at least ``jump`` of quality and at
    least ``dominant`` of its whole rise q_T - q_0. Shares are over the profiles that rise."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[0] == 0 or q.shape[1] < 2:
        raise ValueError(f"profile_shape: need (N >= 1, T + 1 >= 2) qualities, got {q.shape}")
    steps = q.shape[1] - 1
    rises = np.clip(np.diff(q, axis=1), 0.0, None)
    total = q[:, -1] - q[:, 0]
    largest = rises.max(axis=1)
    rose = total > 0
    share = largest[rose] / total[rose]
    at = (rises.argmax(axis=1)[rose] + 1) / steps  # when the largest rise comes, as t = i / T
    return {"profiles": int(q.shape[0]), "rising_fraction": float(rose.mean()),
            "mean_improvements": float((rises > 0).sum(axis=1).mean()),
            "mean_total_rise": float(total.mean()),
            "mean_largest_rise_share": float(share.mean()) if rose.any() else None,
            "dominant_jump_fraction": float(((largest >= jump) & (largest >= dominant * total)
                                             & rose).mean()),
            "largest_rise_t_mean": float(at.mean()) if rose.any() else None,
            "largest_rise_t_sd": float(at.std()) if rose.any() else None,
            "definition": {"jump": jump, "dominant": dominant}}


def budget_study(dataset_dirs, budgets=DEFAULT_BUDGETS, ws=DEFAULT_WS, planners=None,
                 normaliser: str = "ground_truth", seed: int = 0, methods=None,
                 progress: bool = True, normaliser_models: str | None = None,
                 val_fraction: float = 0.2, argv=None, method_opts: dict | None = None,
                 workers: int = 1, instances: int = 1, max_groups: int = 6) -> dict:
    """Train and evaluate every method at every budget (see the module docstring); a JSON-ready
    dict (NaN may remain: pass it through ``offline.reports.finite`` before writing). ``workers`` > 1
    runs the (budget, planner) stages on a process pool, one torch thread each: the networks are
    small, so two processes use two cores better than one process with two threads.
    ``instances`` k > 1: every budget's profiles are those of k instances (at most
    ``max_groups`` groups of k runs per workspace and planner, drawn with ``seed``)."""

    t_start = time.monotonic()
    budgets = [float(b) for b in budgets]
    ws = check_ws(ws)
    methods = list(methods or METHODS)
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise ValueError(f"--methods: unknown {bad}")
    # G is measured against these two: always train them (cheap)
    methods = [m for m in ("fixed_time", "best_fixed_time") if m not in methods] + methods
    dataset_dirs, parts, full, spec = load_datasets(dataset_dirs)
    check_budgets(parts, dataset_dirs, budgets)
    planners = list(planners or planners_in(dataset_dirs))
    # the normaliser's prediction depends on the workspace only: once, at the recorded budget
    # (the derived datasets keep the rows, the ids and the workspaces)
    pred = predicted_optima(full, normaliser, normaliser_models)
    spec["normaliser"] = normaliser or "ground_truth"
    if isinstance(instances, bool) or not isinstance(instances, int) or instances < 1:
        raise ValueError(f"--instances: must be an integer >= 1, got {instances!r}")
    derived = {budget_key(b): _derive(parts, dataset_dirs, b, instances, max_groups, seed, full)
               for b in budgets}  # errors first
    workers = max(1, int(workers or 1))
    splits, shapes = {}, {}

    tasks = []  # one per (budget, planner) stage, in report order
    for b in budgets:
        key = budget_key(b)
        for planner in planners:
            data = profile_set(derived[key], _per_row(pred, full, derived[key]), planner)
            data.spec = {**spec, "budget": b}
            if len(data):  # every complete profile of the planner, training and held-out
                shapes.setdefault(key, {})[planner] = profile_shape(data.q_true)
            train = data.subset(~data.held_out)
            test = data.subset(data.held_out)
            if len(train) == 0:
                raise ValueError(f"--data: no complete {planner} runs outside the held-out "
                                 "workspaces")
            if len(test) == 0:
                print(f"budget-study: {planner}: no held-out profiles in the data; skipped",
                      file=sys.stderr)
                continue
            splits[planner] = {"training_profiles": len(train),
                               "training_workspaces": int(len(np.unique(train.workspace_id))),
                               "test_profiles": len(test),
                               "test_workspaces": int(len(np.unique(test.workspace_id)))}
            tasks.append({"index": len(tasks), "key": key, "planner": planner,
                          "train": train, "test": test,
                          "methods": methods, "ws": ws, "seed": seed,
                          "val_fraction": val_fraction, "method_opts": method_opts or {},
                          "threads": 1 if workers > 1 else None})
    if not tasks:
        raise ValueError("nothing to evaluate: no held-out profiles for any planner")

    bar = StageProgress(len(tasks), progress, "budget-study")
    done = {}

    def accept(i, out):
        _, res, train_s, secs = out
        done[i] = (res, train_s)
        t = tasks[i]
        bar.stage(f"budget {t['key']} s, {t['planner']}: {len(next(iter(res.values())))} "
                  f"methods, {len(t['train'])} train / {len(t['test'])} test profiles, "
                  f"{secs:.1f} s")

    for t in tasks:
        t["progress"] = bar.tty and not (workers > 1 and len(tasks) > 1)  # bars in this process
    try:
        run_stages(run_stage, tasks, list(range(len(tasks))), workers, accept,
                   index_of=lambda out: out[0])
    finally:
        bar.close()

    out_budgets, mean_G, mean_Gb, below, below_cells, saved, used_s, train_seconds = \
        {}, {}, {}, {}, {}, {}, {}, {}
    mean_Gc = {}
    for key in dict.fromkeys(t["key"] for t in tasks):
        b = float(key)
        results, cells = {}, {}
        for t in (t for t in tasks if t["key"] == key):
            res, train_s = done[t["index"]]
            planner, test = t["planner"], t["test"]
            results[planner] = res
            cells[planner] = {w: _cell(rows, test, test.steps, b) for w, rows in res.items()}
            train_seconds.setdefault(key, {})[planner] = train_s
        out_budgets[key] = cells
        names = list(next(iter(next(iter(results.values())).values())))
        summ = {m: summarise(results, m) for m in names}
        mean_G[key] = {m: s["mean_G_fixed_time"] for m, s in summ.items()}
        mean_Gb[key] = {m: s["mean_G_best_fixed_time"] for m, s in summ.items()}
        mean_Gc[key] = {m: {"mean_G": s["mean_G_fixed_time_clear_cells"],
                            "cells": s["clear_cells"]} for m, s in summ.items()}
        below[key] = {m: len(s["cells_below_fixed_time"]) for m, s in summ.items()}
        below_cells[key] = {m: s["cells_below_fixed_time"] for m, s in summ.items()}
        per = {m: [c["methods"][m] for pc in cells.values() for c in pc.values()
                   if m in c["methods"]] for m in names}
        saved[key] = {m: float(np.mean([r["time_saved_fraction"] for r in v]))
                      for m, v in per.items()}
        used_s[key] = {m: float(np.mean([r["mean_planning_time_s"] for r in v]))
                       for m, v in per.items()}

    meta_data = dataset_records(dataset_dirs, parts)
    return {
        "budgets": out_budgets, "mean_G": mean_G, "mean_G_best_fixed_time": mean_Gb,
        "mean_G_clear_cells": mean_Gc,
        "below_fixed_time": below, "below_fixed_time_cells": below_cells,
        "time_saved": saved, "mean_planning_time_s": used_s, "profile_shape": shapes,
        "meta": {"datasets": meta_data, "budgets": [budget_key(b) for b in budgets],
                 "ws": [str(w) for w in ws], "planners": planners, "methods": methods,
                 "normaliser": normaliser or "ground_truth", "seed": seed,
                 "val_fraction": val_fraction, "splits": splits, "instances": instances,
                 "max_groups": max_groups if instances > 1 else None,
                 "train_seconds": train_seconds, "workers": workers,
                 **run_record(argv, t_start)}}


# ----------------------------------------------------------------------------- reports
def _order(names) -> list:
    first = ["oracle", "dos", "model_based", "mlp", "rnn", "fixed_time", "best_fixed_time"]
    last = [FULL_BUDGET, "random"]
    mid = [n for n in names if n not in first and n not in last]
    return [n for n in first if n in names] + mid + [n for n in last if n in names]


def markdown(study: dict) -> str:
    def f(x, fmt="{:.3f}"):
        return "n/a" if x is None or not np.isfinite(x) else fmt.format(x)

    lines = ["# Budget study: stopping policies at several running-time budgets", "",
             "Each budget's profiles are derived from the recorded improvement events "
             "(`ProfileDataset.at_budget`); training and held-out test split, scoring optimum "
             f"and normaliser ({study['meta']['normaliser']}) as in `metareason train` / "
             "`metareason evaluate`. Mean over the (planner, w) cells; G = gap closed vs fixed "
             "time (oracle = 1, fixed time = 0). Time saved: share of the budget not planned.",
             ""]
    k = study["meta"].get("instances") or 1
    if k > 1:
        lines += [f"Profiles of {k} planner instances: the best of {k} runs of a workspace at each "
                  "step, aligned on the time since the request (`parallel.at_instances`), at most "
                  f"{study['meta'].get('max_groups')} groups per workspace and planner.", ""]
    for key, cells in study["budgets"].items():
        names = _order(list(study["mean_G"][key]))
        b = float(key)
        lines += [f"## Budget {key} s", "",
                  "| method | mean G vs fixed time | mean G, cells with a clear oracle gain | "
                  "mean G vs best fixed time | cells below fixed time | time saved | "
                  "mean planning time (s) |",
                  "|---|---|---|---|---|---|---|"]
        for m in names:
            ts = study["time_saved"][key][m]
            ts = float("nan") if ts is None else ts
            gc = (study.get("mean_G_clear_cells") or {}).get(key, {}).get(m, {})
            lines.append(f"| {m} | {f(study['mean_G'][key][m])} | "
                         f"{f(gc.get('mean_G'))} ({gc.get('cells', 0)} cells) | "
                         f"{f(study['mean_G_best_fixed_time'][key][m])} | "
                         f"{study['below_fixed_time'][key][m]} | {f(100 * ts, '{:.0f}')}% "
                         f"({f(ts * b, '{:.2f}')} s) | "
                         f"{f(study['mean_planning_time_s'][key][m], '{:.2f}')} |")
        q = [c["mean_q_end"] for pc in cells.values() for c in pc.values()]
        lines += ["", f"Mean normalised quality at the end of the budget: {np.mean(q):.3f}.", ""]
        shape = (study.get("profile_shape") or {}).get(key)
        if shape:
            d = next(iter(shape.values()))["definition"]
            lines += [f"Profile shape (every complete profile; one dominant jump: the largest "
                      f"one-step rise >= {d['jump']:g} of q and >= {d['dominant']:g} of the "
                      "whole rise):", "",
                      "| planner | profiles | improvements per run | whole rise of q | "
                      "largest rise's share | one dominant jump | largest rise at t (sd) |",
                      "|---|---|---|---|---|---|---|"]
            for planner, s in shape.items():
                lines.append(f"| {planner} | {s['profiles']} | {s['mean_improvements']:.1f} | "
                             f"{s['mean_total_rise']:.3f} | {f(s['mean_largest_rise_share'])} | "
                             f"{100 * s['dominant_jump_fraction']:.1f}% | "
                             f"{f(s['largest_rise_t_mean'], '{:.2f}')} "
                             f"({f(s['largest_rise_t_sd'], '{:.2f}')}) |")
            lines.append("")
    m = study["meta"]
    lines += [f"Data: {', '.join(d['dir'] for d in m['datasets'])}; w {', '.join(m['ws'])}; "
              f"seed {m['seed']}; {m['wall_s']:.0f} s on {m['machine']['machine']} "
              f"({m['machine']['cpus']} CPUs), {m['date']}.", ""]
    return "\n".join(lines)


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def plot(study: dict, path: str) -> str:
    """Two panels against the budget: mean G per method (solid: vs fixed time; dashed: vs best
    fixed time), and the mean planning time each method uses (log scale; the budget itself is
    the full_budget line), one legend for both."""
    import matplotlib  # matplotlib: ~0.55 s with pyplot, only when plotting

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: ~0.55 s with pyplot, only when plotting
    import matplotlib.ticker  # matplotlib: ~0.55 s with pyplot, only when plotting

    keys = list(study["budgets"])
    x = np.array([float(k) for k in keys])
    names = _order(list(study["mean_G"][keys[0]]))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12.5, 4.4))
    shown = [n for n in names if n != "random"]
    lo = 0.0
    for j, m in enumerate(shown):
        c = plt.cm.tab20((2 * j) % 20 + (j // 10) % 2)  # dark hues first, then light ones
        if m not in ("oracle", FULL_BUDGET):  # G of running to the end dwarfs the rest
            lo = min([lo] + [v for k in keys for v in (study["mean_G"][k].get(m),
                                                      study["mean_G_best_fixed_time"][k].get(m))
                             if v is not None and np.isfinite(v)])
            a1.plot(x, [_num(study["mean_G"][k].get(m)) for k in keys], "o-", color=c)
            a1.plot(x, [_num(study["mean_G_best_fixed_time"][k].get(m)) for k in keys], "s--",
                    color=c, alpha=0.7)
        a2.plot(x, [_num(study["mean_planning_time_s"][k].get(m)) for k in keys], "o-",
                color=c, label=m)
    a1.axhline(0, color="k", lw=0.5)
    a1.axhline(1, color="k", lw=0.5, ls=":")
    a1.set_ylim(max(lo, -1.0) - 0.1, 1.1)  # clipped at -1: the learned stops lie near 0
    a1.set_xlabel("budget (s)")
    a1.set_ylabel("mean G (solid: vs fixed time,\ndashed: vs best fixed time; clipped at -1)")
    a1.set_title("gap closed (oracle = 1, fixed time = 0)")
    a2.set_xlabel("budget (s)")
    a2.set_ylabel("mean planning time (s)")
    a2.set_yscale("log")
    for axis in (a2.yaxis.set_major_formatter, a2.yaxis.set_minor_formatter):
        axis(matplotlib.ticker.FormatStrFormatter("%g"))
    a2.set_title("planning time used (the budget: full_budget)")
    a2.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    for a in (a1, a2):
        a.set_xticks(x)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["budget_study", "budget_key", "check_budgets", "markdown", "plot", "profile_shape",
           "DEFAULT_BUDGETS", "FULL_BUDGET"]


def read_study(path: str) -> dict:
    """The JSON of an earlier budget study (`metareason budget-study --from-json`); a file that
    cannot be read or is not one is a ValueError naming it."""
    return read_study_json(path, ("budgets", "mean_G", "mean_G_best_fixed_time", "time_saved",
                                  "meta"), "budget-study")


def write_study(study: dict, json_path: str | None = None, out: str | None = None,
                plot_path: str | None = None) -> str:
    """The study's JSON, report (:func:`markdown`) and picture (:func:`plot`), each where a path
    is given; returns the report."""
    report = write_study_files(study, markdown(study), json_path, out)
    if plot_path:
        plot(study, plot_path)
    return report


__all__ += ["read_study", "write_study"]
