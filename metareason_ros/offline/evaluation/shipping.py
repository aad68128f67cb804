"""Stopping-policy files into a shipped model set, through the gate (offline/evaluation/gate.py).

A trained set (``<dir>/policies/<planner>/<method>.npz``) is judged on an evaluation of it
(`metareason evaluate --json`): every file that passes is copied into the shipped set with a
``held_out`` block in its manifest (the gate's test and its per-w cells: what the
meta-reasoner reads to warn about a method below fixed time); a refused file is not written,
the previous file (or none) stays, and the message names the file, the cell and by how much.
``reports/checks.json`` keeps each file's outcome under ``gate``.
"""
from __future__ import annotations

import json
import os
import shutil

from metareason_ros.offline.evaluation.gate import TEST, GateResult, judge_table3
from metareason_ros.core.modelfiles import load_model, manifest_path, save_model
from metareason_ros.offline.reports import dump_json, finite

HELD_OUT_KEY = "held_out"


def _policies(models: str) -> str:
    sub = os.path.join(models, "policies")
    return sub if os.path.isdir(sub) or not os.path.isdir(models) else models


def policy_files(models: str) -> list:
    """(path, planner, method) of every policy file of a set, in a stable order."""
    base, out = _policies(models), []
    if not os.path.isdir(base):
        return out
    for planner in sorted(os.listdir(base)):
        d = os.path.join(base, planner)
        if os.path.isdir(d):
            out += [(os.path.join(d, f), planner, f[:-4]) for f in sorted(os.listdir(d))
                    if f.endswith(".npz")]
    return out


def load_evaluation(path: str) -> dict:
    with open(path, encoding="utf-8") as f:
        ev = json.load(f)
    if "table3" not in ev:
        raise ValueError(f"{path}: not an evaluation of `metareason evaluate --json` (no "
                         "'table3')")
    return ev


def held_out_block(result: GateResult, evaluation: str) -> dict:
    """The manifest's record of the gate: its test, verdict and cells."""
    return finite({"evaluation": manifest_path(evaluation), "test": TEST,
                   "passed": result.passed, "baseline": result.baseline,
                   "cells": [c.to_dict() for c in result.cells]})


def _write_stamped(src: str, dst: str, block: dict) -> None:
    """``src``'s arrays and manifest with ``block`` as its held_out record, to ``dst``."""
    man, arrays = load_model(src)
    if man.get(HELD_OUT_KEY) == block and os.path.abspath(src) == os.path.abspath(dst):
        return
    man = {k: v for k, v in man.items() if k not in ("arrays", "arrays_sha256", "format",
                                                     "format_version")}
    man[HELD_OUT_KEY] = block
    save_model(dst, man, arrays)


def ship(candidates: str, dest: str, evaluation: str, log=print) -> list:
    """Copy the files of ``candidates`` that pass the gate on ``evaluation`` into ``dest``
    (comparison baselines included: a refused one is left out too); also its normaliser files, which
    Table I checks, not this gate. Returns one outcome dict per file."""
    t3 = load_evaluation(evaluation)["table3"]
    outcomes = []
    for path, planner, method in policy_files(candidates):
        target = os.path.join(dest, "policies", planner, f"{method}.npz")
        r = judge_table3(manifest_path(target), method, planner, t3)
        kept = os.path.isfile(target)
        if r.ships:
            _write_stamped(path, target, held_out_block(r, evaluation))
        else:
            log(f"gate: {r.message()}; " + ("the previous file stays" if kept else
                                            "none shipped"))
        outcomes.append({**r.to_dict(), "shipped": r.ships, "previous_kept": kept and
                         not r.ships, "candidate": manifest_path(path)})
    src = os.path.join(candidates, "normaliser")
    if os.path.isdir(src) and os.path.abspath(src) != os.path.abspath(
            os.path.join(dest, "normaliser")):
        os.makedirs(os.path.join(dest, "normaliser"), exist_ok=True)
        for f in sorted(os.listdir(src)):
            shutil.copy2(os.path.join(src, f), os.path.join(dest, "normaliser", f))
    return outcomes


def gate_in_place(dest: str, evaluation: str, remove: bool, log=print) -> list:
    """Judge the files of a shipped set on ``evaluation`` (an evaluation of that set): record
    the verdict in each file's manifest; a refused file is removed when ``remove`` (else kept,
    with its record, and reported). Returns one outcome dict per file."""
    t3 = load_evaluation(evaluation)["table3"]
    outcomes = []
    for path, planner, method in policy_files(dest):
        r = judge_table3(manifest_path(path), method, planner, t3)
        if not r.ships:
            log(f"gate: {r.message()}" + ("; removed from the shipped set" if remove else ""))
        if r.ships or not remove:  # a file that stays carries its record (the node reads it)
            _write_stamped(path, path, held_out_block(r, evaluation))
        else:
            os.remove(path)
        outcomes.append({**r.to_dict(), "shipped": r.ships or not remove})
    return outcomes


def record(checks_path: str, outcomes: list, dest: str, keep_refused: bool = False) -> dict:
    """Merge ``outcomes`` into ``checks_path``'s ``gate`` (replacing the entries of ``dest``'s
    files, keeping other sets'; with ``keep_refused`` also the recorded refusals of candidates
    that ``outcomes`` do not judge again); a shipped policy that fails the gate is a failure."""
    try:
        with open(checks_path, encoding="utf-8") as f:
            checks = json.load(f)
    except (OSError, ValueError):
        checks = {"ok": True, "failures": []}
    prefix = manifest_path(os.path.join(dest, "policies")) + os.sep
    judged = {_key(o, dest) for o in outcomes}
    gate = {k: v for k, v in (checks.get("gate") or {}).items() if not k.startswith(prefix)
            or (keep_refused and not v.get("shipped") and k not in judged)}
    for o in outcomes:
        gate[_key(o, dest)] = o
    checks["gate"] = dict(sorted(gate.items()))
    bad = [f"gate: {o['message']}" for o in gate.values()
           if o.get("shipped") and not o.get("passed")]
    failures = [f for f in checks.get("failures", []) if not f.startswith("gate: ")] + bad
    checks["failures"] = failures
    checks["ok"] = not failures
    checks["gate_test"] = TEST
    os.makedirs(os.path.dirname(os.path.abspath(checks_path)), exist_ok=True)
    with open(checks_path, "w", encoding="utf-8") as f:
        f.write(json.dumps(json.loads(dump_json(finite(checks))), indent=1) + "\n")
    return checks


def _key(outcome: dict, dest: str) -> str:
    return manifest_path(os.path.join(dest, "policies", outcome["planner"],
                                      f"{outcome['method']}.npz"))
