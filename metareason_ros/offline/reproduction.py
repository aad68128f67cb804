"""`metareason reproduce`'s pipeline: the paper's Tables I-III with our methods, regenerated.

Steps (each resumable or cheap to redo; datasets already complete are reused, not regenerated):
1. generate the datasets (:func:`generate_datasets`): the five training distributions with
   RRT*, PRM* and Lazy PRM* sharing each workspace, and the three predictor distributions
   (normaliser labels);
2. train (:func:`train_models`) the CNN normaliser on all eight, then every stopping policy on
   the mixture of the five (its q from that CNN), into the candidates' directory;
3. evaluate the candidates (Table III) and ship them through the gate
   (offline/evaluation/gate.py, offline/evaluation/shipping.py);
4. evaluate the shipped set (:func:`evaluate_set`): Table III, the transition model's Table II
   and the normaliser's Tables I and II, pictures beside them;
5. write ``REPORT.md`` (:func:`report`) with our numbers next to the paper's, plus
   ``checks.json`` (:func:`checks`, and the gate's outcome per model file under ``gate``).

:func:`gate_shipped` (``--only gate``) applies the gate to the shipped set from its evaluation
already in ``<out>/table3.json``, without compute. :func:`reproduce` runs the steps.
"""
from __future__ import annotations

import json
import math
import os
import platform
import shlex
import sys
import time

from metareason_ros.core import defaults
from metareason_ros.offline.reports import dump_json, finite, nulls_to_nan, with_not_shipped
from metareason_ros.core.planning.planner import WORK_MODEL
from metareason_ros.offline.generation.datasets import GenerateSpec, ReferenceSpec
from metareason_ros.offline.generation.dataset_jobs import (generate_with_report, relabel_datasets,
                                                            rerun_datasets)
from metareason_ros.offline.training.training_jobs import train_cnn_normaliser, train_policies
from metareason_ros.offline.evaluation.heldout import evaluate_models, write_evaluation
from metareason_ros.offline.evaluation.normaliser_tables import (evaluate_normalisers, markdown,
                                                                 plot_predictions)
from metareason_ros.offline.evaluation import paper
from metareason_ros.offline.evaluation.scoring import summarise
from metareason_ros.offline.evaluation.shipping import gate_in_place, record, ship

TRAINING_ENVS = ("two_passages", "forest", "maze", "bugtrap", "rooms")
PREDICTOR_ENVS = ("predictor_1", "predictor_2", "predictor_3")
PLANNERS = ("RRTstar", "PRMstar", "LazyPRMstar")
WS = (0.8, 0.6, 0.4, 0.2)

# Published sizes = scripts/generate_datasets.sh (same specs, so its datasets are reused).
SIZES = {
    # the committed datasets: 376 workspaces per training distribution (forest 368, maze 320,
    # rooms 360: the sizes scripts/dataset_sizes.py checks), 80 per predictor distribution;
    # runs on the v1 work clock without the lattice search at generation ("legacy"), then the
    # lattice optima and PRM*'s rerun beside them (as scripts/generate_datasets.sh)
    "published": dict(workspaces=376, runs=4, legacy=True,
                      workspaces_per_env={"forest": 368, "maze": 320, "rooms": 360},
                      running_time=1.0, steps=200, ref_time=3.0,
                      ref_planners=("RRTstar", "BITstar"), pred_workspaces=80,
                      pred_ref_planners=("BITstar", "RRTstar"), pred_running_time=0.25,
                      pred_steps=50, pred_ref_time=1.5, seed=2021),
    "quick": dict(workspaces=3, runs=2, running_time=0.3, steps=50, ref_time=0.6,
                  ref_planners=("RRTstar",), pred_workspaces=4, pred_ref_planners=("RRTstar",),
                  pred_running_time=0.1,
                  pred_steps=20, pred_ref_time=0.5, seed=7),
}
EXPECTED_FILES = ("table3.md", "table3.json", "table3.png", "normaliser.md", "normaliser.json",
                  "normaliser.png", "REPORT.md", "checks.json")
NORMALISERS = defaults.TABLE_NORMALISERS  # the normalisers of Tables I and II


def _say(msg: str) -> None:
    print(msg, flush=True)


# ----------------------------------------------------------------------------- generate
def dataset_specs(root: str, s: dict, runs: int | None = None, workspaces: int | None = None,
                  predictor_workspaces: int | None = None) -> tuple[list, list, list]:
    """([(directory, GenerateSpec)] of sizes ``s`` under ``root``, one per distribution; the
    training and the predictor dataset directories). ``runs``, ``workspaces`` and
    ``predictor_workspaces`` replace the sizes' own."""

    legacy = bool(s.get("legacy"))
    common = dict(seed=s["seed"], clock="work", work_model="v1" if legacy else WORK_MODEL,
                  events=not legacy)
    per_env = s.get("workspaces_per_env", {})
    specs, train_dirs, pred_dirs = [], [], []
    for env in TRAINING_ENVS:
        out = os.path.join(root, env)
        specs.append((out, GenerateSpec(
            env=env, planner=",".join(PLANNERS),
            workspaces=workspaces or per_env.get(env, s["workspaces"]),
            runs_per_workspace=runs or s["runs"], running_time=s["running_time"],
            steps=s["steps"], reference=ReferenceSpec(tuple(s["ref_planners"]), 1, s["ref_time"],
                                                      lattice=not legacy), **common)))
        train_dirs.append(out)
    for env in PREDICTOR_ENVS:
        out = os.path.join(root, env)
        specs.append((out, GenerateSpec(
            env=env, planner="RRTstar", workspaces=predictor_workspaces or s["pred_workspaces"],
            runs_per_workspace=1, running_time=s["pred_running_time"], steps=s["pred_steps"],
            reference=ReferenceSpec(tuple(s["pred_ref_planners"]), 1, s["pred_ref_time"],
                                    lattice=not legacy), **common)))
        pred_dirs.append(out)
    return specs, train_dirs, pred_dirs


def spec_argv(spec, out: str, workers: int | None = None, ray: str | None = None) -> list:
    """The `metareason generate` command line of a spec of :func:`dataset_specs` (the options
    they set; the others are generate's defaults)."""
    ref = spec.reference
    argv = ["generate", "--env", spec.env, "--planner", spec.planner, "--workspaces",
            str(spec.workspaces), "--runs-per-workspace", str(spec.runs_per_workspace),
            "--running-time", str(spec.running_time), "--steps", str(spec.steps),
            "--reference-planners", *ref.planners, "--reference-seeds", str(ref.seeds),
            "--reference-time", str(ref.running_time), "--seed", str(spec.seed), "--clock",
            spec.clock, "--no-progress", "--out", out]
    argv += (["--workers", str(workers)] if workers else []) + (["--ray", ray] if ray else [])
    if spec.work_model != WORK_MODEL:
        argv += ["--work-model", spec.work_model]
    if not ref.lattice:
        argv.append("--no-lattice-optimum")
    if not spec.events:
        argv.append("--no-events")
    return argv


def generate_argv(root: str, s: dict, args) -> tuple[list, list, list]:
    """The `metareason generate` commands equivalent to :func:`generate_datasets` with sizes
    ``s`` and ``args``' workers, ray, runs, workspaces and predictor_workspaces (one argv per
    distribution), and the training and predictor dataset directories."""
    specs, train_dirs, pred_dirs = dataset_specs(root, s, args.runs, args.workspaces,
                                                 args.predictor_workspaces)
    return ([spec_argv(spec, out, args.workers, args.ray) for out, spec in specs], train_dirs,
            pred_dirs)


def generate_datasets(root: str, s: dict, workers: int | None = None, ray: str | None = None,
                      runs: int | None = None, workspaces: int | None = None,
                      predictor_workspaces: int | None = None, log=_say) -> tuple[list, list]:
    """Step 1: the datasets of :func:`dataset_specs` (a complete one is reused); with legacy
    sizes then the lattice optima of all and PRM*'s rerun on the training ones. Returns the
    training and predictor dataset directories."""
    specs, train_dirs, pred_dirs = dataset_specs(root, s, runs, workspaces, predictor_workspaces)
    for out, spec in specs:
        log(f"reproduce: generate {out}")
        log(generate_with_report(spec, out, workers=workers, ray=ray, progress=False)[1])
    if s.get("legacy"):
        log("reproduce: lattice optima")
        for path, done in relabel_datasets(train_dirs + pred_dirs, workers, False):
            log(json.dumps({path: done}))
        log("reproduce: PRMstar rerun")
        for path, done in rerun_datasets(train_dirs, "PRMstar", workers, False):
            log(json.dumps({path: done}))
    return train_dirs, pred_dirs


# ----------------------------------------------------------------------------- train
def _commands(argv) -> tuple[str, str]:
    """The command lines the policy and the CNN manifests record (`metareason train`'s)."""
    argv = list(argv or [])
    quoted = " ".join(shlex.quote(a) for a in argv[1:])
    policy = ("metareason " + quoted if argv and argv[0].endswith("metareason")
              else " ".join(shlex.quote(a) for a in argv))
    return policy, "metareason " + quoted


def train_models(train_dirs, pred_dirs, models: str, quick: bool, seed: int, argv=None,
                 log=_say) -> list:
    """Step 2: the CNN normaliser on every dataset into ``models/normaliser/cnn``, then every
    stopping policy of every planner on the training datasets, its q from that CNN (as the
    policies will meet it), into ``models/policies/<planner>/<method>.npz``; ``quick``: small
    networks, few epochs (as `metareason train --quick`). The manifests record ``argv`` (the
    process's command line) as their command. Returns one summary per policy file."""
    command, cnn_command = _commands(argv)
    stem = os.path.join(models, "normaliser", "cnn")
    log(f"reproduce: train the CNN normaliser -> {stem}")
    log(dump_json(train_cnn_normaliser(list(train_dirs) + list(pred_dirs), stem, seed=seed,
                                       quick=quick, progress=True, command=cnn_command)))
    log("reproduce: train every stopping policy (normaliser cnn) -> "
        + os.path.join(models, "policies"))
    trained = train_policies(train_dirs, "all", os.path.join(models, "policies"), None,
                             list(WS), seed=seed, normaliser="cnn", models=models, quick=quick,
                             progress=False, command=command)
    log(json.dumps({"trained": trained}, indent=None))
    return trained


# ----------------------------------------------------------------------------- evaluate
def evaluate_candidates(train_dirs, candidates: str, log=_say) -> str:
    """Table III of the freshly trained files (``<candidates>/table3.json``, which the gate
    reads, and its report); returns the JSON's path."""
    path = os.path.join(candidates, "table3.json")
    log(f"reproduce: evaluate the candidates {candidates}")
    ev = evaluate_models(train_dirs, candidates, WS, normaliser="cnn", table2=False)
    log(write_evaluation(ev, json_path=path, md_path=os.path.join(candidates, "table3.md"),
                         data=list(train_dirs), models=candidates)[:-1])
    return path


def evaluate_set(train_dirs, pred_dirs, models: str, out: str, log=_say) -> None:
    """Step 4: Tables III and II of the set ``models`` (``<out>/table3.*``) and the
    normalisers' Tables I and II (``<out>/normaliser.*``)."""

    log(f"reproduce: evaluate the shipped set {models}")
    ev = evaluate_models(train_dirs, models, WS, normaliser="cnn")
    log(write_evaluation(ev, json_path=os.path.join(out, "table3.json"),
                         md_path=os.path.join(out, "table3.md"),
                         plot_path=os.path.join(out, "table3.png"), data=list(train_dirs),
                         models=models)[:-1])
    log(f"reproduce: evaluate the normalisers on {models}")
    res = evaluate_normalisers(list(pred_dirs) + list(train_dirs), models,
                               list(NORMALISERS), list(WS), "RRTstar", "model_based",
                               False)
    problems = res.pop("_problems")
    md = markdown(res["table_1"], res["table_2"], list(WS), False)
    log(md)
    with open(os.path.join(out, "normaliser.md"), "w", encoding="utf-8") as f:
        f.write(md)
    with open(os.path.join(out, "normaliser.json"), "w", encoding="utf-8") as f:
        f.write(dump_json(finite(res)) + "\n")
    plot_predictions(res["table_1"], problems, os.path.join(out, "normaliser.png"))


# ----------------------------------------------------------------------------- report
def _cells(t3: dict):
    """(planner, w, {method: {mean, ci, G_fixed_time, ...}}) from evaluate's JSON."""
    for planner, per_w in t3.get("table3", {}).items():
        for w, methods in per_w.items():
            yield planner, float(w), methods


def checks(out: str) -> dict:
    """Consistency of a report directory; every failure is listed by name."""
    failures, n_cells = [], 0
    for f in EXPECTED_FILES[:-2]:
        if not os.path.isfile(os.path.join(out, f)) or not os.path.getsize(os.path.join(out, f)):
            failures.append(f"missing or empty: {f}")
    try:
        t3 = json.load(open(os.path.join(out, "table3.json")))
        for planner, w, methods in _cells(t3):
            n_cells += 1
            oracle = methods.get("oracle", {}).get("mean")
            for m, r in methods.items():
                if not isinstance(r, dict) or "mean" not in r:
                    continue
                if oracle is not None and r["mean"] > oracle + 1e-9:
                    failures.append(f"{planner} w={w:g}: {m} ({r['mean']:.4f}) above the oracle "
                                    f"({oracle:.4f})")
                ci = r.get("ci")
                # a method whose every test profile scores the same has a zero-width CI, but
                # not every method of a cell (random stopping varies)
                if ci is None or not ci >= 0:
                    failures.append(f"{planner} w={w:g}: {m} CI width {ci} not valid")
            if not any(isinstance(r, dict) and (r.get("ci") or 0) > 0 for r in methods.values()):
                failures.append(f"{planner} w={w:g}: no method has a positive CI width")
    except (OSError, ValueError) as exc:
        failures.append(f"table3.json unreadable: {exc}")
    if n_cells == 0:
        failures.append("table3.json: no (planner, w) cell")
    try:
        nj = json.load(open(os.path.join(out, "normaliser.json")))
        for name, r in nj["table_1"].items():
            for d, v in r["per_distribution"].items():
                if not (0 < v["n"] and v["accuracy"] <= 100.0):
                    failures.append(f"normaliser {name} on {d}: bad accuracy {v}")
    except (OSError, ValueError, KeyError) as exc:
        failures.append(f"normaliser.json unreadable: {exc}")
    return {"ok": not failures, "cells": n_cells, "failures": failures}


def report(out: str, meta: dict) -> str:
    """REPORT.md: our tables beside the paper's."""
    lines = [f"# Reproduction report ({meta['sizes']} sizes)", "",
             meta.get("header") or
             f"Date {meta['date']}, machine: {meta['machine']}, command: `{meta['command']}`, "
             f"wall time {meta['wall_s']:.0f} s.", ""] + meta.get("notes", [])
    try:
        nj = json.load(open(os.path.join(out, "normaliser.json")))
        t1 = nj["table_1"]
        names = list(t1)
        lines += ["## Table I: normaliser accuracy (%), held-out problems", "",
                  "| distribution | paper CNN | " + " | ".join(f"ours: {n}" for n in names) + " |",
                  "|---|---|" + "---|" * len(names)]
        for d in sorted({d for r in t1.values() for d in r["per_distribution"]}):
            ref = paper.TABLE_1.get(d)
            lines.append(f"| {d} | {ref if ref is not None else '-'} | " + " | ".join(
                f"{t1[n]['per_distribution'][d]['accuracy']:.2f}"
                if d in t1[n]["per_distribution"] else "-" for n in names) + " |")
        lines += ["", "## Table II (normaliser study): utility of the model-based policy, RRT*",
                  "", "| distribution | normaliser | ours: mean predicted (m) | ours: U w=0.8 "
                  "| paper: predicted | paper: U |", "|---|---|---|---|---|---|"]
        for d, per in sorted(nj.get("table_2", {}).items()):
            if d.startswith("_"):
                continue
            for n, r in per.items():
                u = r.get("0.8")
                pl = paper.TABLE_2_LENGTH.get(d, {}).get(n)
                pu = paper.TABLE_2_UTILITY.get(d, {}).get(n)
                lines.append(
                    f"| {d} | {n} | {t1[n]['per_distribution'][d]['mean_predicted']:.1f} | "
                    + (f"{u['mean']:.3f} ± {u['ci95'] if u['ci95'] is not None else math.nan:.3f}"
                       if u else "-") + " | "
                    + (f"{pl:.1f}" if pl else "-") + " | "
                    + (f"{pu[0]:.2f} ± {pu[1]:.2f}" if pu else "-") + " |")
    except (OSError, ValueError, KeyError) as exc:
        lines += [f"(normaliser tables unavailable: {exc})"]
    lines += ["", "## Table III: mean utility, 95% CI and G (gap to the oracle closed, against "
              "the paper's fixed time)", ""]
    try:
        t3 = json.load(open(os.path.join(out, "table3.json")))
        rows, apart = [], t3.get("not_shipped") or {}
        for planner, w, methods in _cells(t3):
            pc = paper.TABLE_3.get(planner, {}).get(w, {})
            extra = {f"{m} (not shipped)": r for key, more in
                     (apart.get("table3", {}).get(planner) or {}).items() if float(key) == w
                     for m, r in more.items()}
            for m, r in {**methods, **extra}.items():
                if not isinstance(r, dict) or "mean" not in r:
                    continue
                pm = pc.get(m.split(" ")[0])
                g = r.get("G_fixed_time")
                gci = r.get("G_fixed_time_ci95")
                gtxt = f"{g:.2f}" if isinstance(g, (int, float)) else "-"
                if gci and m not in ("oracle", "fixed_time") and all(
                        isinstance(x, (int, float)) and math.isfinite(x) for x in gci):
                    gtxt += f" [{gci[0]:.2f}, {gci[1]:.2f}]"
                pg = (paper.table_3_gap(planner, w, m.split(" ")[0]) if pm and m not in
                      ("oracle", "fixed_time") else None)
                rows.append(f"| {planner} | {w:g} | {m} | {r['mean']:.3f} ± "
                            f"{r.get('ci', float('nan')):.3f} | " + gtxt + " | "
                            + (f"{pm[0]:.3f} ± {pm[1]:.3f}" if pm else "-") + " | "
                            + (f"{pg:.2f}" if pg is not None else "-") + " |")
        lines += ["U ± 95% CI clustered by workspace; G with its 95% interval from a bootstrap "
                  "over the held-out workspaces.", "",
                  "| planner | w | method | ours: U ± CI | ours: G [95%] | paper: U ± CI | "
                  "paper: G |", "|---|---|---|---|---|---|---|", *rows]
        lines += ["", "Mean G over the (planner, w) cells, per method (ours: dos):", "",
                  "| method | mean G vs fixed time | mean G vs best fixed time | cells below fixed "
                  "time (paired difference's 95% CI below 0) |", "|---|---|---|---|"]
        summary = {**t3.get("summary", {}), **{f"{m} (not shipped)": r for m, r in
                                                (apart.get("summary") or {}).items()}}
        for m, r in sorted(summary.items(),
                           key=lambda kv: -kv[1].get("mean_G_fixed_time", -1e9)):
            lines.append(f"| {m} | {r.get('mean_G_fixed_time', float('nan')):.3f} | "
                         f"{r.get('mean_G_best_fixed_time', float('nan')):.3f} | "
                         f"{', '.join(r.get('cells_below_fixed_time', [])) or 'none'} |")
        lines += ["", "## Table II (transition model): held-out loss per transition and "
                  "estimation time", "", "| planner | features | ours: loss | ours: estimate s "
                  "| paper: loss | paper: time s |", "|---|---|---|---|---|---|"]
        for planner, rows2 in t3.get("table2", {}).items():
            for r in rows2:
                key = r["features"].replace("q_prev", "q_prev")
                pl = paper.TABLE_2_MODEL.get(key)
                lines.append(f"| {planner} | {r['features']} | {r['nll_mean']:.3f} | "
                             f"{r['estimate_s']:.3f} | " + (f"{pl[0]}" if pl else "-") + " | "
                             + (f"{pl[1]}" if pl and pl[1] is not None else "-") + " |")
    except (OSError, ValueError) as exc:
        lines += [f"(Table III unavailable: {exc})"]
    lines += ["", "Pictures: table3.png (utility per method and w), normaliser.png (predicted vs "
              "optimal length).", ""]
    text = "\n".join(lines)
    with open(os.path.join(out, "REPORT.md"), "w", encoding="utf-8") as f:
        f.write(text)
    return text


NO_FILE = ("oracle", "random")  # Table III's methods that need no model file


def restrict_evaluation(ev: dict, shipped: dict) -> dict:
    """``evaluate``'s JSON with only the methods of ``shipped`` ({planner: methods}) and the
    oracle and random stopping in ``table3`` and ``summary``: each method's figures are its own
    on the same test profiles, so what is left is what an evaluation of the shipped files
    gives. The other methods' rows move to ``not_shipped`` (``table3`` and ``summary``, merged
    with those already there): evaluated, refused by the gate, kept so that Table III still
    compares with the paper's baselines."""
    keep = lambda p, m: m in NO_FILE or m in shipped.get(p, ())  # noqa: E731
    table3 = {p: {w: {m: r for m, r in rows.items() if keep(p, m)}
                  for w, rows in per_w.items()} for p, per_w in ev["table3"].items()}
    apart = {p: {w: dict(rows) for w, rows in per_w.items()}
             for p, per_w in ((ev.get("not_shipped") or {}).get("table3") or {}).items()}
    for p, per_w in ev["table3"].items():
        for w, rows in per_w.items():
            out = {m: r for m, r in rows.items() if not keep(p, m)}
            if out:
                apart.setdefault(p, {}).setdefault(w, {}).update(out)
    methods = sorted({m for per_w in table3.values() for rows in per_w.values() for m in rows
                      if m != "oracle"})
    nan3 = nulls_to_nan(table3)
    result = {**ev, "table3": table3, "summary": {m: summarise(nan3, m) for m in methods}}
    result.pop("not_shipped", None)
    if apart:
        both = nulls_to_nan(with_not_shipped({"table3": table3,
                                              "not_shipped": {"table3": apart}}))
        names = sorted({m for per_w in apart.values() for rows in per_w.values() for m in rows})
        result["not_shipped"] = {"table3": apart,
                                 "summary": {m: summarise(both, m) for m in names}}
    return result


def with_refused_rows(ev: dict, candidates_ev: dict, refused: list) -> dict:
    """``ev`` (an evaluation of the shipped set) with the rows of the gate's ``refused``
    (planner, method) pairs taken from the candidates' evaluation on the same test profiles,
    under ``not_shipped`` (see :func:`restrict_evaluation`)."""
    merged = {p: {w: dict(rows) for w, rows in per_w.items()} for p, per_w in ev["table3"].items()}
    for planner, method in refused:
        for w, rows in (candidates_ev.get("table3", {}).get(planner) or {}).items():
            if method in rows and w in merged.get(planner, {}):
                merged[planner][w][method] = rows[method]
    shipped = {}
    for p, per_w in ev["table3"].items():
        for rows in per_w.values():
            shipped.setdefault(p, set()).update(m for m in rows if m not in NO_FILE)
    return restrict_evaluation({**ev, "table3": merged}, shipped)


def _write_checks(out: str, result: dict) -> None:
    """checks.json, keeping the gate's entries of other model sets (budget_models.sh's)."""
    path = os.path.join(out, "checks.json")
    try:
        with open(path, encoding="utf-8") as f:
            result = {**result, "gate": json.load(f).get("gate", {})}
    except (OSError, ValueError):
        pass
    with open(path, "w", encoding="utf-8") as f:
        f.write(dump_json(result) + "\n")


def write_table3(out: str, ev: dict) -> None:
    """``<out>/table3.json``, its report ``table3.md`` and picture ``table3.png`` from ``ev``."""
    write_evaluation(ev, json_path=os.path.join(out, "table3.json"),
                     md_path=os.path.join(out, "table3.md"),
                     plot_path=os.path.join(out, "table3.png"))


def gate_shipped(models: str, out: str, argv: list) -> int:
    """``--only gate``: the gate on the shipped set from ``<out>/table3.json``, refused files
    removed, Table III and the report rewritten without them, checks.json with the outcome."""
    path = os.path.join(out, "table3.json")
    outcomes = gate_in_place(models, path, remove=True)
    shipped = {}
    for o in outcomes:
        if o["shipped"]:
            shipped.setdefault(o["planner"], set()).add(o["method"])
    with open(path, encoding="utf-8") as f:
        ev = json.load(f)
    removed = sorted(f"{o['planner']}/{o['method']}" for o in outcomes if not o["shipped"])
    ev = restrict_evaluation(ev, shipped)
    ev["gate"] = {"command": "metareason " + " ".join(argv), "date": time.strftime("%Y-%m-%d"),
                  "removed": sorted(set(removed) | set((ev.get("gate") or {}).get("removed",
                                                                                 [])))}
    write_table3(out, ev)
    header, notes = None, []
    try:  # the evaluation's own date and command stay at the top of the report
        with open(os.path.join(out, "REPORT.md"), encoding="utf-8") as f:
            header = f.read().split("\n")[2] or None
    except (OSError, IndexError):
        pass
    notes = [f"Then `{ev['gate']['command']}` ({ev['gate']['date']}): the gate "
             "(offline/evaluation/gate.py) removed from the shipped set the policy files below "
             "fixed time beyond the noise in some cell (" + (", ".join(ev["gate"]["removed"])
                                                             or "none") + "); the tables "
             "below are those of the files that ship (checks.json, `gate`).", ""]
    report(out, {"sizes": "published", "header": header, "notes": notes, "date": "",
                 "machine": "", "command": "", "wall_s": 0.0})
    _write_checks(out, checks(out))
    result = record(os.path.join(out, "checks.json"), outcomes, models)
    print(dump_json({"out": out, "models": models, "removed": ev["gate"]["removed"],
                     "ok": result["ok"], "failures": result["failures"]}))
    return 0 if result["ok"] else 1


def reproduce(sizes: str, out: str, root: str, models: str, candidates: str,
              only: str | None = None, workers: int | None = None, ray: str | None = None,
              runs: int | None = None, workspaces: int | None = None,
              predictor_workspaces: int | None = None, argv=None) -> int:
    """The steps (``only``: one of generate, train, evaluate, gate; the others must have run)
    with sizes ``SIZES[sizes]``: datasets under ``root``, training into ``candidates``, the
    gate into ``models``, the report into ``out``. ``argv`` is the process's command line (the
    report and the manifests record it). Returns the exit status: 1 when a check fails."""
    argv = list(sys.argv if argv is None else argv)
    s = SIZES[sizes]
    os.makedirs(out, exist_ok=True)
    if only == "gate":
        return gate_shipped(models, out, argv[1:])
    t0 = time.monotonic()
    train_dirs = [os.path.join(root, e) for e in TRAINING_ENVS]
    pred_dirs = [os.path.join(root, e) for e in PREDICTOR_ENVS]
    if only in (None, "generate"):
        train_dirs, pred_dirs = generate_datasets(root, s, workers, ray, runs, workspaces,
                                                  predictor_workspaces)
    if only in (None, "train"):
        train_models(train_dirs, pred_dirs, candidates, sizes == "quick", s["seed"], argv)
    if only in (None, "evaluate"):
        shipped, cand_eval = [], None
        if os.path.isdir(os.path.join(candidates, "policies")):
            cand_eval = evaluate_candidates(train_dirs, candidates)
            shipped = ship(candidates, models, cand_eval)
        evaluate_set(train_dirs, pred_dirs, models, out)
        refused = [(o["planner"], o["method"]) for o in shipped if not o["shipped"]]
        if refused:  # Table III keeps the refused files' rows apart, as not shipped
            with open(os.path.join(out, "table3.json"), encoding="utf-8") as f:
                ev = json.load(f)
            with open(cand_eval, encoding="utf-8") as f:
                write_table3(out, with_refused_rows(ev, json.load(f), refused))
        meta = {"sizes": sizes, "date": time.strftime("%Y-%m-%d"),
                "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python "
                           f"{platform.python_version()}",
                "command": "metareason " + " ".join(argv[1:]),
                "wall_s": time.monotonic() - t0}
        report(out, meta)
        _write_checks(out, checks(out))
        # the shipped files judged on the shipped set's own evaluation (a previous file kept in
        # place is judged on the new data too); refused candidates beside them
        final = gate_in_place(models, os.path.join(out, "table3.json"), remove=False)
        present = {(o["planner"], o["method"]) for o in final}
        final += [o for o in shipped if (o["planner"], o["method"]) not in present]
        result = record(os.path.join(out, "checks.json"), final, models)
        print(dump_json({"out": out, "models": models, "ok": result["ok"],
                         "cells": result.get("cells"), "failures": result["failures"],
                         "refused": [o["message"] for o in shipped if not o["shipped"]]}))
        return 0 if result["ok"] else 1
    return 0
