"""The shipping gate: a policy file below fixed time in some held-out cell is not shipped (the
message names the file, the cell and by how much), and the meta-reasoner warns, naming the better
shipped method, when it is asked for a method whose manifest records such a cell."""
import json
import math
import os

import numpy as np
import pytest

from metareason_ros.offline.reports import dump_json, finite
from metareason_ros.offline.evaluation.shipping import gate_in_place, record, ship
from metareason_ros.offline.evaluation.gate import CellDiff, cell_diff, judge, judge_table3
from metareason_ros.offline.evaluation.scoring import evaluate
from metareason_ros.core.modelfiles import read_manifest
from metareason_ros.core.policies.registry import load_policy_for, save_policy
from metareason_ros.core.policies.simple import BestFixedTimePolicy, FixedTimePolicy
from metareason_ros.offline.training.synthetic_profiles import synthetic_profiles
from metareason_ros.core.models import (AUTO_POLICIES, below_fixed_time_warning, load_policy,
                                          shipped_manifests)

WS = (0.8, 0.6, 0.4, 0.2)
PLANNER = "RRTstar"


@pytest.fixture(scope="module")
def profiles():
    data = synthetic_profiles(n_workspaces=60, runs=4, steps=50, seed=3)
    return data.split_by_workspace(0.4, seed=0)  # (train, held-out)


def _write(directory, policy, method):
    path = os.path.join(directory, "policies", PLANNER, f"{method}.npz")
    return save_policy(policy, path, {"method": method, "planner": PLANNER, "w": list(WS),
                                      "seed": 0, "command": "test_model_gate"})


def _evaluation(directory, test, path):
    """`metareason evaluate --json`'s table3 for the files of ``directory`` on ``test``."""
    methods = sorted(f[:-4] for f in os.listdir(os.path.join(directory, "policies", PLANNER)))
    pols = {m: load_policy_for(directory, m, PLANNER) for m in methods}
    with open(path, "w", encoding="utf-8") as f:
        f.write(dump_json(finite({"table3": {PLANNER: evaluate(pols, test, WS)}})))
    return path


def stops_at_once():
    """A well-formed best_fixed_time file whose mean quality is flat: its best step is step 0
    for every w, so it stops every run at once."""
    return BestFixedTimePolicy(np.zeros(51))


def test_a_policy_that_stops_at_once_is_refused_naming_the_cell(profiles, tmp_path):
    train, test = profiles
    cand, dest = str(tmp_path / "cand"), str(tmp_path / "shipped")
    _write(cand, FixedTimePolicy.fit(train, WS), "fixed_time")
    _write(cand, stops_at_once(), "best_fixed_time")
    ev = _evaluation(cand, test, str(tmp_path / "eval.json"))
    said = []
    outcomes = {o["method"]: o for o in ship(cand, dest, ev, log=said.append)}
    shipped = os.path.join(dest, "policies", PLANNER)
    assert os.listdir(shipped) == ["fixed_time.npz"]  # the bad file was not written
    bad = outcomes["best_fixed_time"]
    assert not bad["passed"] and not bad["shipped"] and not bad["previous_kept"]
    assert len(said) == 1 and "best_fixed_time.npz: refused" in said[0], said
    assert "none shipped" in said[0]
    t3 = json.load(open(ev))["table3"][PLANNER]
    below = []
    for w in WS:
        r = t3[str(w)]["best_fixed_time"]
        cell = f"{PLANNER} w={w:g}: {r['diff_fixed_time']:+.3f} ± {r['diff_fixed_time_ci']:.3f}"
        if r["diff_fixed_time"] + r["diff_fixed_time_ci"] < 0:  # the message names the cell
            below.append(f"{PLANNER} w={w:g}")
            assert cell + " against fixed time" in said[0], said[0]
        else:
            assert cell not in said[0]
    # stopping at once loses the quality gain where time is cheap enough to spend
    assert {f"{PLANNER} w=0.8", f"{PLANNER} w=0.6"} <= set(below)
    assert bad["cells_below_fixed_time"] == below
    # the shipped file carries the gate's record: its cells, none below fixed time
    held = read_manifest(os.path.join(shipped, "fixed_time.npz"))["held_out"]
    assert held["passed"] and [c["w"] for c in held["cells"]] == list(WS)
    assert not any(c["below_fixed_time"] for c in held["cells"])


def test_a_refused_candidate_leaves_the_previous_file_in_place(profiles, tmp_path):
    train, test = profiles
    cand, dest = str(tmp_path / "cand"), str(tmp_path / "shipped")
    previous = _write(dest, BestFixedTimePolicy.fit(train), "best_fixed_time")
    before = open(previous, "rb").read()
    _write(cand, FixedTimePolicy.fit(train, WS), "fixed_time")
    _write(cand, stops_at_once(), "best_fixed_time")
    said = []
    outcomes = ship(cand, dest, _evaluation(cand, test, str(tmp_path / "e.json")), said.append)
    assert open(previous, "rb").read() == before
    assert "the previous file stays" in said[0]
    assert [o["previous_kept"] for o in outcomes if o["method"] == "best_fixed_time"] == [True]
    # checks.json: the gate's outcome per file; a refused candidate is not a shipped failure
    checks = record(str(tmp_path / "checks.json"), outcomes, dest)
    assert checks["ok"], checks["failures"]
    key = os.path.relpath(os.path.join(dest, "policies", PLANNER, "best_fixed_time.npz"))
    if key.startswith(".."):
        key = os.path.abspath(key)
    assert not checks["gate"][key]["shipped"]


def test_gate_in_place_removes_a_shipped_file_below_fixed_time(profiles, tmp_path):
    train, test = profiles
    dest = str(tmp_path / "shipped")
    _write(dest, FixedTimePolicy.fit(train, WS), "fixed_time")
    bad = _write(dest, stops_at_once(), "best_fixed_time")
    ev = _evaluation(dest, test, str(tmp_path / "e.json"))
    said = []
    kept = gate_in_place(dest, ev, remove=False, log=said.append)
    assert os.path.exists(bad) and "refused" in said[0]
    checks = record(str(tmp_path / "checks.json"), kept, dest)
    assert not checks["ok"] and any("best_fixed_time.npz" in f for f in checks["failures"])
    gate_in_place(dest, ev, remove=True, log=said.append)
    assert not os.path.exists(bad) and "removed from the shipped set" in said[-1]


def test_the_gate_is_the_paired_test_of_table_iii(profiles):
    """cell_diff gives evaluate's paired difference and interval; a cell fails only when the
    interval lies wholly below 0; an untestable cell does not fail; no cells: refused."""
    train, test = profiles
    pols = {"fixed_time": FixedTimePolicy.fit(train, WS), "best_fixed_time": stops_at_once()}
    res = evaluate(pols, test, WS)
    from metareason_ros.offline.evaluation.scoring import utilities_of

    u_bad = utilities_of(pols["best_fixed_time"], test, 0.6)
    u_ft = utilities_of(pols["fixed_time"], test, 0.6)
    c = cell_diff(PLANNER, 0.6, u_bad, u_ft, test.workspace_id)
    assert c.diff == pytest.approx(res["0.6"]["best_fixed_time"]["diff_fixed_time"])
    assert c.ci == pytest.approx(res["0.6"]["best_fixed_time"]["diff_fixed_time_ci"])
    assert c.below
    with pytest.raises(ValueError, match="paired"):
        cell_diff(PLANNER, 0.6, u_bad[:-1], u_ft, test.workspace_id)
    assert CellDiff(PLANNER, 0.4, -0.05, 0.01).below
    assert not CellDiff(PLANNER, 0.4, -0.005, 0.01).below  # within the noise
    assert not CellDiff(PLANNER, 0.4, -0.05, math.nan).below  # untestable
    r = judge("f.npz", "mlp", PLANNER, [CellDiff(PLANNER, 0.8, 0.01, 0.01),
                                        CellDiff(PLANNER, 0.4, -0.05, 0.01, 0.1, 0.15)])
    assert not r.passed and not r.ships
    assert "RRTstar w=0.4: -0.050 ± 0.010 against fixed time (U 0.100 vs 0.150)" in r.message()
    none = judge_table3("f.npz", "mlp", "PRMstar", {"RRTstar": {}})
    assert not none.passed and "no held-out cells" in none.problem
    # a comparison baseline below fixed time is refused like any other file, and says that
    # Table III keeps its rows apart
    base = judge("f.npz", "fixed_quality", PLANNER, [CellDiff(PLANNER, 0.4, -0.05, 0.01)])
    assert not base.ships and not base.passed and base.baseline
    assert "refused (a comparison baseline: Table III keeps its rows as not shipped)" \
        in base.message()
    assert judge("f.npz", "fixed_quality", PLANNER, [CellDiff(PLANNER, 0.4, 0.0, 0.01)]).ships


def _man(method, cells):
    return {"method": method, "held_out": {"evaluation": "reports/table3.json", "cells": [
        {"w": w, "mean": m, "diff_fixed_time": d, "diff_fixed_time_ci": ci,
         "fixed_time_mean": m - d, "below_fixed_time": d + ci < 0} for w, m, d, ci in cells]}}


def test_the_warning_names_the_cell_and_the_better_shipped_method():
    bad = _man("rnn", [(0.8, 0.49, 0.04, 0.01), (0.6, 0.15, -0.10, 0.012)])
    shipped = {"rnn": bad, "dos": _man("dos", [(0.8, 0.50, 0.05, 0.01), (0.6, 0.27, 0.02, 0.01)]),
               "mlp": _man("mlp", [(0.6, 0.26, 0.01, 0.01)]),
               "fixed_quality": _man("fixed_quality", [(0.6, 0.30, -0.05, 0.01)])}
    text = below_fixed_time_warning("rnn", PLANNER, 0.6, bad, shipped)
    assert "policy 'rnn' for RRTstar" in text and "below fixed time at w 0.6" in text
    assert "-0.100 ± 0.012" in text and "(U 0.150 against fixed time's 0.250)" in text
    # the best shipped method in that cell that is not below fixed time itself
    assert "the better shipped method there is 'dos' (U 0.270): set policy: dos" in text
    near = below_fixed_time_warning("rnn", PLANNER, 0.55, bad, shipped)
    assert "w 0.6, the evaluated w nearest to 0.55" in near
    assert below_fixed_time_warning("rnn", PLANNER, 0.8, bad, shipped) == ""  # passes there
    assert below_fixed_time_warning("dos", PLANNER, 0.6, shipped["dos"], shipped) == ""
    assert below_fixed_time_warning("mlp", PLANNER, 0.6, {"method": "mlp"}, shipped) == ""
    alone = below_fixed_time_warning("rnn", PLANNER, 0.6, bad, {"rnn": bad})
    assert "no other shipped method" in alone


def test_the_loader_warns_by_name_and_auto_passes_over_such_a_file(profiles, tmp_path):
    train, test = profiles
    d = str(tmp_path / "models")
    _write(d, FixedTimePolicy.fit(train, WS), "fixed_time")
    _write(d, stops_at_once(), "best_fixed_time")
    gate_in_place(d, _evaluation(d, test, str(tmp_path / "e.json")), remove=False,
                  log=lambda _: None)
    assert set(shipped_manifests(d, PLANNER)) == {"fixed_time", "best_fixed_time"}
    named = load_policy("best_fixed_time", planner=PLANNER, w=0.6, model_dir=d)
    assert named.name == "best_fixed_time" and "below fixed time at w 0.6" in named.warning
    assert "set policy: fixed_time" in named.warning
    auto = load_policy("auto", planner=PLANNER, w=0.6, model_dir=d)
    assert auto.name == "fixed_time" and not auto.warning and not auto.fallback
    assert "passed over best_fixed_time" in auto.note
    assert "rnn" not in AUTO_POLICIES


def test_only_gate_removes_the_refused_files_and_their_rows(profiles, tmp_path):
    """`metareason reproduce --only gate` on a shipped set and its evaluation: the refused file
    goes, Table III (JSON and report) loses its rows, which move apart (``not_shipped``), and
    every other method's figures and summary stay exactly those of the evaluation."""
    from metareason_ros.offline.reports import table3_markdown
    from metareason_ros.offline.reproduction import gate_shipped
    from metareason_ros.offline.evaluation.scoring import summarise

    train, test = profiles
    models, out = str(tmp_path / "models"), tmp_path / "reports"
    out.mkdir()
    _write(models, FixedTimePolicy.fit(train, WS), "fixed_time")
    from metareason_ros.offline.training.policy_training import train_method

    _write(models, train_method("model_based", train, WS)[0], "model_based")
    bad = _write(models, stops_at_once(), "best_fixed_time")
    pols = {m: load_policy_for(models, m, PLANNER)
            for m in ("fixed_time", "model_based", "best_fixed_time")}
    res = {PLANNER: evaluate(pols, test, WS)}
    ev = {"normaliser": "ground_truth", "w": list(WS), "data": ["synthetic"], "models": models,
          "test": {PLANNER: {"test_profiles": len(test), "test_workspaces": 24}},
          "table3": res, "table2": {}, "summary": {m: summarise(res, m) for m in pols}}
    (out / "table3.json").write_text(json.dumps(json.loads(dump_json(finite(ev)))))
    gate_shipped(models, str(out), ["reproduce", "--only", "gate"])
    assert not os.path.exists(bad)
    after = json.loads((out / "table3.json").read_text())
    assert after["gate"]["removed"] == [f"{PLANNER}/best_fixed_time"]
    before = json.loads(dump_json(finite(ev)))
    for w in map(str, WS):
        assert set(after["table3"][PLANNER][w]) == {"oracle", "fixed_time", "model_based"}
        assert after["table3"][PLANNER][w]["model_based"] == \
            before["table3"][PLANNER][w]["model_based"]
    assert set(after["summary"]) == {"fixed_time", "model_based"}
    assert after["summary"]["model_based"] == before["summary"]["model_based"]
    for w in map(str, WS):
        assert after["not_shipped"]["table3"][PLANNER][w] == \
            {"best_fixed_time": before["table3"][PLANNER][w]["best_fixed_time"]}
    assert after["not_shipped"]["summary"]["best_fixed_time"] == \
        before["summary"]["best_fixed_time"]
    md = (out / "table3.md").read_text()
    assert md == table3_markdown(after)[0]
    assert "best_fixed_time" not in md.split("## Evaluated, not shipped")[0].split("## Table")[1]
    assert "| best_fixed_time | 4 |" in md.split("## Evaluated, not shipped")[1]
    assert "| model_based | 4 |" in md
    assert "removed from the shipped set the policy files" in (out / "REPORT.md").read_text()
    gate = json.loads((out / "checks.json").read_text())["gate"]
    assert [o["shipped"] for k, o in gate.items() if k.endswith("best_fixed_time.npz")] == [False]
