"""The shipped default models: every file loads, its manifest validates, and each policy decides
on recorded profiles through the same objects the meta-reasoner node uses."""
import json
import os

import numpy as np
import pytest

from metareason_ros.core.modelfiles import read_manifest
from metareason_ros.core.normalise.named import load_normaliser
from metareason_ros.core.policies import EpisodeContext, load_policy_for

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = os.path.join(ROOT, "models")
PLANNERS = ("RRTstar", "PRMstar", "LazyPRMstar")
REQUIRED = ("model_based", "mlp", "dos", "fixed_time", "best_fixed_time")
LEARNED = ("model_based", "mlp", "rnn", "dos")
RECORDED = json.load(open(os.path.join(ROOT, "test", "data", "recorded_profiles.json")))


def test_models_are_small_enough_for_git():
    total = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(MODELS) for f in fs)
    assert 0 < total <= 30 * 2**20, total


def _row(ws, w):
    """The row of a per-w table trained for exactly this w (the shipped grids hold 0.8, 0.2)."""
    k = int(np.argmin(np.abs(np.asarray(ws, float) - w)))
    assert abs(ws[k] - w) < 1e-9, (list(ws), w)
    return k


def _rescaled(step, trained, steps):
    return int(step) if not trained or trained == steps else int(round(step * steps / trained))


def _expected_stop(method, planner, w, man, arrays, costs, ctx):
    """The stop step recomputed another way than the node's per-step reset/decide calls: from
    the file's own arrays for the table rules, the batched computation for the learned ones."""
    from metareason_ros.core.planning.profile import normalised_time

    T = len(costs) - 1
    if method in LEARNED:
        fresh = load_policy_for(MODELS, method, planner, w)
        return int(fresh.stop_steps(costs[None], [ctx])[0])
    if method == "fixed_time":
        k = _row(arrays["ws"], w)
        return min(T, _rescaled(arrays["values"][k], man["params"].get("steps"), T))
    if method == "best_fixed_time":
        mean_q = arrays["mean_q"]
        trained = len(mean_q) - 1
        best = int(np.argmax(w * mean_q - (1 - w) * normalised_time(trained)))
        return min(T, _rescaled(best, trained, T))
    raise AssertionError(f"no recomputation for {method}")


@pytest.mark.parametrize("planner", PLANNERS)
def test_every_policy_loads_validates_and_decides(planner):
    from metareason_ros.core.modelfiles import load_model

    profile = next(p for p in RECORDED["profiles"] if p["planner"] == planner)
    costs = np.asarray(profile["costs"])
    T = len(costs) - 1
    stops = {}
    for method in REQUIRED:
        path = os.path.join(MODELS, "policies", planner, f"{method}.npz")
        man = read_manifest(path)
        assert man["method"] == method and man["planner"] == planner
        for key in ("format_version", "seed", "command"):
            assert key in man, (path, key)
        assert man.get("data") or man.get("training_data"), path
        man, arrays = load_model(path, method)
        for w in (0.8, 0.2):
            ctx = EpisodeContext(w=w, predicted_optimum=profile["optimum"],
                                 first_cost=float(costs[0]), steps=T, levels=30,
                                 running_time=profile["running_time"])
            policy = load_policy_for(MODELS, method, planner, w)
            policy.reset(ctx)  # as the meta-reasoner node does: reset, then one call per step
            stop = next((i for i, c in enumerate(costs) if policy.decide(i, float(c))), T)
            assert stop == _expected_stop(method, planner, w, man, arrays, costs, ctx), \
                (method, w)
            stops[method, w] = stop
    # the learned rules read the profile: not all of them wait for the end of the running time
    assert any(stops[m, 0.2] < T for m in LEARNED if m in REQUIRED), stops


def test_the_budget_sets_learned_their_budget_and_decide():
    """models/budgets/<b>s: every policy there learned b s profiles (its manifest says so, as the
    meta-reasoner's choice of set assumes), loads and decides on a recorded profile; the set
    holds every planner's DOS, the method `auto` picks."""
    from metareason_ros.core.models import budget_model_dirs

    sets = budget_model_dirs(MODELS)
    assert sets, "no model set for another budget ships"
    for budget, d in sets.items():
        for planner in PLANNERS:
            files = sorted(os.listdir(os.path.join(d, "policies", planner)))
            assert "dos.npz" in files, (d, planner)
            profile = next(p for p in RECORDED["profiles"] if p["planner"] == planner)
            costs = np.asarray(profile["costs"])
            for f in files:
                man = read_manifest(os.path.join(d, "policies", planner, f))
                assert man["planner"] == planner and man["data"]["running_time"] == budget, f
                ctx = EpisodeContext(w=0.8, predicted_optimum=profile["optimum"],
                                     first_cost=float(costs[0]), steps=len(costs) - 1,
                                     levels=30, running_time=budget)
                policy = load_policy_for(d, man["method"], planner, 0.8)
                policy.reset(ctx)  # as the node does: reset, then one call per step
                stop = next((i for i, c in enumerate(costs) if policy.decide(i, float(c))),
                            len(costs) - 1)
                batched = load_policy_for(d, man["method"], planner, 0.8)
                assert stop == int(batched.stop_steps(costs[None], [ctx])[0]), (d, f)


def test_cnn_normaliser_loads_and_predicts_sensibly():
    from metareason_ros.offline.generation import distributions
    from metareason_ros.core.normalise.normalisers import StraightLine

    cnn = load_normaliser("cnn", MODELS)
    man = cnn.manifest
    assert man["format_version"] == 1
    p = distributions.sample("two_passages", 123456)
    predicted = cnn.predict(p.workspace, p.start, p.goal)
    straight = StraightLine().predict(p.workspace, p.start, p.goal)
    assert straight * 0.9 < predicted < straight * 3.0


def test_cnn_held_out_accuracy_is_what_its_manifest_says():
    """The manifest's held-out accuracy (the README quotes it), recomputed. The labels are the
    ones the shipped CNN was trained and scored on, frozen in test/data (the datasets' optima
    may be relabelled later; the model and its manifest must then be refreshed together): on
    the held-out problems of two predictor distributions the shipped CNN scores the manifest's
    per-distribution figure, and the overall figure is the problem-weighted mean of the
    per-distribution ones over n_held_out problems."""
    from metareason_ros.offline.training.cnn_training import accuracy
    from metareason_ros.offline.generation.datasets import is_held_out, load_dataset

    with open(os.path.join(ROOT, "test", "data", "cnn_held_out_labels.json")) as f:
        frozen = json.load(f)["distributions"]
    cnn = load_normaliser("cnn_net", MODELS)  # the manifest's figures are the network's
    metrics = cnn.manifest["metrics"]
    per = metrics["held_out_accuracy_per_distribution"]
    counts = {env: len(rows) for env, rows in frozen.items()}
    assert set(counts) == set(per) and sum(counts.values()) == metrics["n_held_out"]
    mean = sum(counts[e] * per[e] for e in counts) / sum(counts.values())
    assert metrics["held_out_accuracy"] == pytest.approx(mean, abs=1e-9)
    dirs = {d["env"]: d["dir"] for d in cnn.manifest["training_data"]}
    for env in ("predictor_1", "predictor_3"):
        ds = load_dataset(os.path.join(ROOT, dirs[env]))
        rows = frozen[env]
        held = sorted(wid for wid, w in ds.workspaces.items()
                      if is_held_out(ds.workspace(wid), w["start"], w["goal"]))
        assert [wid for wid, _ in rows] == held, env  # the split is the content hash's
        predicted = [cnn.predict(ds.workspace(wid), tuple(ds.workspaces[wid]["start"]),
                                 tuple(ds.workspaces[wid]["goal"])) for wid, _ in rows]
        got = accuracy(predicted, [label for _, label in rows])
        assert got == pytest.approx(per[env], abs=1e-4), env


def _policy_files():
    for root, _dirs, files in os.walk(MODELS):
        for f in sorted(files):
            if f.endswith(".npz"):
                yield os.path.join(root, f)


def test_no_shipped_policy_is_below_fixed_time_and_each_records_the_gate():
    """Every shipped policy file carries the shipping gate's record (manifest ``held_out``: the
    paired test against fixed time on its set's held-out profiles), and none is below fixed
    time in any cell, the comparison baselines included; reports/checks.json names each file's
    outcome, and `policy: auto` offers only methods that pass."""
    from metareason_ros.core.models import AUTO_POLICIES

    checks = json.load(open(os.path.join(ROOT, "reports", "checks.json")))["gate"]
    files = list(_policy_files())
    assert len(files) >= 3 * len(REQUIRED)
    for path in files:
        man = read_manifest(path)
        held = man["held_out"]
        assert held["cells"] and {c["planner"] for c in held["cells"]} == {man["planner"]}
        below = [c["w"] for c in held["cells"] if c["below_fixed_time"]]
        for c in held["cells"]:  # the record says what its numbers say
            assert c["below_fixed_time"] == (c["diff_fixed_time"] + c["diff_fixed_time_ci"] < 0)
        outcome = checks[os.path.relpath(path, ROOT)]
        assert outcome["shipped"] and outcome["method"] == man["method"]
        assert not below and held["passed"] and outcome["passed"], (path, below)
    # the refused files are not shipped (the RNN: below fixed time in 5 cells of Table III)
    refused = [k for k, o in checks.items() if not o["shipped"]]
    assert all(not os.path.exists(os.path.join(ROOT, k)) for k in refused)
    assert "rnn" not in AUTO_POLICIES


def test_table_iii_of_the_shipped_set_has_no_method_below_fixed_time():
    """reports/table3.json is the evaluation of the files that ship: no method there but random
    stopping (no file) is below fixed time in any cell; the comparison baselines the gate
    refused keep their rows under ``not_shipped``, each with a cell below fixed time, and no
    file of theirs is in the shipped set."""
    ev = json.load(open(os.path.join(ROOT, "reports", "table3.json")))
    for m, s in ev["summary"].items():
        assert m == "random" or not s["cells_below_fixed_time"], (m, s["cells_below_fixed_time"])
    apart = ev["not_shipped"]["summary"]
    assert {"fixed_quality", "cost_convergence_tuned", "projection"} <= set(apart)
    for m, s in apart.items():
        assert s["cells"] == 12 and s["cells_below_fixed_time"], m
        assert m not in ev["summary"]
        for planner in PLANNERS:
            assert not os.path.exists(os.path.join(MODELS, "policies", planner, f"{m}.npz"))
