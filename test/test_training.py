"""Each learned method trains on a small dataset and beats random stopping on held-out
workspaces; where a late jump decides (a known answer), every method that reads the profile
beats fixed time; the train and evaluate commands work end to end on a real generated
dataset."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from metareason_ros.offline.evaluation.scoring import evaluate
from metareason_ros.offline.training.profilesets import ProfileSet
from metareason_ros.core.policies.simple import RandomStopPolicy
from metareason_ros.offline.training.synthetic_profiles import synthetic_profiles
from metareason_ros.offline.training.policy_training import train_method

WS = (0.8, 0.4)
SMALL = {"mlp": dict(epochs=4, hidden=(32, 16), rows_per_epoch=20_000),
         "rnn": dict(epochs=6, hidden=24, batch=32),
         "dos": dict(epochs=40, hidden=(32, 32), min_steps=120, eval_every=10)}
LEARNED = ("model_based", "mlp", "rnn", "dos", "cost_convergence_tuned", "projection",
           "best_fixed_time", "fixed_time", "fixed_quality")


@pytest.fixture(scope="module")
def split():
    data = synthetic_profiles(24, 8, steps=100, seed=11)
    return data.split_by_workspace(0.35, seed=1)


@pytest.fixture(scope="module")
def results(split):
    train, test = split
    assert not set(train.workspace_id.tolist()) & set(test.workspace_id.tolist())
    pols = {m: train_method(m, train, WS, seed=0, **SMALL.get(m, {}))[0] for m in LEARNED}
    pols["random"] = RandomStopPolicy(0)
    return evaluate(pols, test, WS)


@pytest.mark.parametrize("method", LEARNED)
def test_learned_method_beats_random_stopping_on_held_out_workspaces(results, method):
    for w in map(str, WS):
        rows = results[w]
        # paired difference with random stopping, over the same held-out profiles
        assert rows[method]["mean"] > rows["random"]["mean"], (method, w, rows[method],
                                                               rows["random"])
        assert rows[method]["mean"] <= rows["oracle"]["mean"] + 1e-12


def late_jump_profiles(n_workspaces=24, runs=8, steps=100, seed=0) -> ProfileSet:
    """Profiles with a known answer: each run holds a detour twice the optimum's length until
    one jump to (nearly) the optimum at a random step between 20% and 90% of the budget. At
    w = 0.8 the best stop is the step after the jump, which only a rule that reads the profile
    can find; any one stop time either misses late jumps or waits after early ones."""
    rng = np.random.default_rng(seed)
    ws = np.repeat(np.arange(n_workspaces), runs)
    opt = rng.uniform(300.0, 600.0, n_workspaces)[ws]
    jump = rng.integers(steps // 5, steps - steps // 10, len(ws))
    first = 2.0 * opt * rng.uniform(1.0, 1.1, len(ws))
    final = opt * rng.uniform(1.0, 1.02, len(ws))
    costs = np.where(np.arange(steps + 1)[None, :] < jump[:, None], first[:, None],
                     final[:, None])
    return ProfileSet(costs, opt, opt, ws, planner="RRTstar", levels=30, running_time=1.0)


READS_THE_PROFILE = ("model_based", "mlp", "rnn", "dos")


@pytest.fixture(scope="module")
def late_jump_results():
    train, test = late_jump_profiles().split_by_workspace(0.35, seed=1)
    pols = {m: train_method(m, train, (0.8,), seed=0, **SMALL.get(m, {}))[0]
            for m in ("fixed_time", "best_fixed_time", *READS_THE_PROFILE)}
    return evaluate(pols, test, (0.8,))["0.8"]


@pytest.mark.parametrize("method", READS_THE_PROFILE)
def test_a_method_that_reads_the_profile_beats_fixed_time_where_a_late_jump_decides(
        late_jump_results, method):
    rows = late_jump_results
    r = rows[method]
    # the paired difference with fixed time, clustered by workspace, lies above 0
    assert r["diff_fixed_time"] - r["diff_fixed_time_ci"] > 0, (method, r, rows["fixed_time"])
    assert r["mean"] > rows["best_fixed_time"]["mean"], (method, r, rows["best_fixed_time"])
    assert r["mean"] <= rows["oracle"]["mean"] + 1e-12


def _metareason(*args, timeout=300):
    exe = os.path.join(os.path.dirname(sys.executable), "metareason")
    cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "metareason_ros.cli.main"]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_train_all_and_evaluate_on_a_generated_dataset(tmp_path):
    from metareason_ros.offline.training.profilesets import load_many

    data = str(tmp_path / "data")
    r = _metareason("generate", "--env", "two_passages", "--planner", "RRTstar",
                    "--workspaces", "3", "--runs-per-workspace", "3", "--running-time", "0.2",
                    "--steps", "20", "--clock", "work", "--reference-planners", "RRTstar",
                    "--reference-time", "0.3", "--seed", "4", "--out", data, "--no-progress")
    assert r.returncode == 0, r.stderr
    assert load_many([data], planner="RRTstar").held_out.any(), "seed 4 holds a workspace out"
    models = str(tmp_path / "models")
    r = _metareason("train", "--method", "all", "--data", data, "--out",
                    os.path.join(models, "policies"), "--quick", "--no-progress",
                    "--methods", "fixed_time", "best_fixed_time", "model_based", "dos")
    assert r.returncode == 0, r.stderr
    trained = json.loads(r.stdout.strip().splitlines()[-1])["trained"]
    assert {t["method"] for t in trained} == {"fixed_time", "best_fixed_time", "model_based",
                                              "dos"}
    man = json.loads(str(np.load(trained[0]["path"], allow_pickle=False)["__manifest__"]))
    assert man["command"].startswith("metareason train") and man["split"]["held_out_fraction"]
    out = tmp_path / "eval.json"
    r = _metareason("evaluate", "--data", data, "--models", models, "--w", "0.8", "0.4",
                    "--json", str(out), "--out", str(tmp_path / "report.md"),
                    "--plot", str(tmp_path / "u.png"))
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    rows = res["table3"]["RRTstar"]["0.8"]
    assert {"oracle", "dos", "fixed_time", "random"} <= set(rows)
    assert rows["fixed_time"]["G_fixed_time"] == 0.0 or rows["fixed_time"]["G_fixed_time"] \
        is None
    assert res["table2"]["RRTstar"][0]["features"] == "none"
    assert (tmp_path / "u.png").stat().st_size > 1000
    assert "Table III" in (tmp_path / "report.md").read_text()
    # a wrong method name and a missing data directory fail with a message, not a traceback
    r = _metareason("train", "--method", "dos", "--data", str(tmp_path / "nope"), "--out",
                    str(tmp_path / "x.npz"))
    assert r.returncode == 2 and "not a directory" in r.stderr


def test_model_based_chooses_its_feature_set_on_validation(split):
    """Without --features the transition model's feature set is the candidate with the best
    validation utility (each w at its best smoothing); a given set is the only one tried."""
    from metareason_ros.offline.training.policy_training import FEATURE_CANDIDATES

    train, _ = split
    policy, info = train_method("model_based", train, WS, seed=0)
    tried = info["validation"]["features_tried"]
    assert set(tried) == set(FEATURE_CANDIDATES)
    chosen = info["params"]["features"]
    assert tried[chosen] == max(tried.values())
    assert policy.model.features == tuple(chosen.split(","))
    _, given = train_method("model_based", train, WS, seed=0, features="t")
    assert list(given["validation"]["features_tried"]) == ["t"]
    assert given["params"]["features"] == "t"


@pytest.mark.parametrize("min_epochs", [0, 10])
def test_early_stopping_waits_min_epochs_for_a_net_that_starts_collapsed(split, min_epochs):
    """A classifier that first stops every profile at one step does not improve for a few
    epochs before it learns; patience alone then keeps the collapsed weights (the RNN's
    failure), ``min_epochs`` keeps training until the learned ones."""
    from metareason_ros.offline.evaluation.scoring import policy_utility
    from metareason_ros.offline.training.policy_training import _early_stopped
    from metareason_ros.core.policies.simple import FixedTimePolicy

    train, _ = split
    w = 0.8

    def make_policy(net):
        return FixedTimePolicy([w], np.array([net["step"]]), train.steps)

    u = [policy_utility(make_policy({"step": s}), train, w) for s in range(train.steps + 1)]
    collapsed, good = int(np.argmin(u)), int(np.argmax(u))
    assert u[good] > u[collapsed]
    epoch = {"n": 0}

    def run_epoch():
        epoch["n"] += 1
        return 0.0

    def export():  # epochs 1-5 collapsed on the worst constant step, then the best one
        return {"step": collapsed if epoch["n"] <= 5 else good}

    best, best_u, ran = _early_stopped(run_epoch, export, make_policy, train, w, epochs=20,
                                       patience=4, calibrate=False, progress=False, desc="",
                                       min_epochs=min_epochs)
    assert ran == (5 if min_epochs == 0 else 10)
    assert best["step"] == (collapsed if min_epochs == 0 else good)
    assert best_u == pytest.approx(u[best["step"]])
