"""`metareason budget-study` on a tiny dataset with improvement events, made by the real CLI."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
METHODS = ["fixed_time", "best_fixed_time", "model_based"]
BUDGETS = (0.2, 0.4)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("budget") / "ds"
    proc = subprocess.run(
        [sys.executable, "-m", "metareason_ros.cli.main", "generate", "--env", "two_passages",
         "--planner", "RRTstar", "--workspaces", "6", "--runs-per-workspace", "2",
         "--running-time", "0.4", "--steps", "20", "--clock", "work", "--seed", "3",
         "--reference-planners", "RRTstar", "--reference-time", "0.4", "--no-lattice-optimum",
         "--out", str(out), "--workers", "1", "--no-progress"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return str(out)


@pytest.fixture(scope="module")
def study(dataset):
    from metareason_ros.offline.studies.budget import budget_study

    return budget_study([dataset], budgets=BUDGETS, methods=METHODS, progress=False, seed=0)


def test_structure_and_bounds(study):
    assert list(study["budgets"]) == ["0.2", "0.4"]
    for key in ("mean_G", "mean_G_best_fixed_time", "below_fixed_time", "time_saved"):
        assert list(study[key]) == ["0.2", "0.4"], key
    names = {"oracle", *METHODS, "full_budget", "random"}
    for b, per_planner in study["budgets"].items():
        budget = float(b)
        assert list(per_planner) == ["RRTstar"]
        cells = per_planner["RRTstar"]
        assert list(cells) == ["0.8", "0.6", "0.4", "0.2"]
        for w, cell in cells.items():
            assert set(cell["methods"]) == names
            assert {"gain_fixed_time", "ci"} <= set(cell["oracle_gap"])
            assert 0.0 <= cell["mean_q_end"] <= 1.0
            u_oracle = cell["methods"]["oracle"]["U"]
            for m, r in cell["methods"].items():
                assert {"U", "ci", "G", "G_best_fixed_time", "mean_planning_time_s"} <= set(r)
                assert u_oracle >= r["U"] - 1e-12, (b, w, m)
                assert 0.0 <= r["mean_planning_time_s"] <= budget + 1e-12, (b, w, m)
            assert cell["methods"]["full_budget"]["mean_planning_time_s"] == pytest.approx(budget)
            assert cell["methods"]["fixed_time"]["G"] == 0.0
        assert set(study["mean_G"][b]) == names
        assert all(isinstance(v, int) for v in study["below_fixed_time"][b].values())
        assert study["time_saved"][b]["full_budget"] == pytest.approx(0.0)
        assert all(0.0 <= v <= 1.0 for v in study["time_saved"][b].values())
        shape = study["profile_shape"][b]["RRTstar"]
        assert shape["profiles"] == 12  # every complete run, training and held-out
        assert 0.0 <= shape["dominant_jump_fraction"] <= shape["rising_fraction"] <= 1.0
    meta = study["meta"]
    assert meta["budgets"] == ["0.2", "0.4"] and meta["seed"] == 0
    assert meta["datasets"][0]["fingerprint"] and meta["datasets"][0]["runs_per_planner"] == {
        "RRTstar": 12}
    json.dumps(study)  # JSON-ready (NaN aside, which the CLI maps to null)


def test_the_values_the_study_can_know(dataset, study):
    """What holds by construction: the oracle closes the whole gap (G 1) and fixed time none
    (G 0); the oracle's U is the best stop of each held-out profile cut to the budget; the
    timeout's U at a budget cut from the recorded run is that run's utility at the step the
    budget ends (its q there, t = 1 of the shorter budget)."""
    from metareason_ros.offline.generation.datasets import load_dataset
    from metareason_ros.offline.evaluation.scoring import mean_utilities
    from metareason_ros.offline.training.profilesets import load_many, profile_set

    ds = load_dataset(dataset)
    full = load_many([dataset], planner="RRTstar")  # the recorded 0.4 s profiles
    full_test = full.subset(full.held_out)
    assert full.steps == 20
    for b in study["budgets"]:
        assert study["mean_G"][b]["oracle"] == 1.0 and study["mean_G"][b]["fixed_time"] == 0.0
        cut = profile_set(ds.at_budget(float(b), ds.steps), None, "RRTstar")
        cut_test = cut.subset(cut.held_out)
        end = round(full.steps * float(b) / 0.4)  # the recorded step at which budget b ends
        np.testing.assert_array_equal(cut_test.costs[:, -1], full_test.costs[:, end])
        for w, cell in study["budgets"][b]["RRTstar"].items():
            m, w = cell["methods"], float(w)
            assert m["oracle"]["G"] == 1.0 and m["fixed_time"]["G"] == 0.0, (b, w)
            assert m["oracle"]["U"] == pytest.approx(mean_utilities(cut_test, w)["oracle"])
            u_end = w * full_test.q_true[:, end] - (1.0 - w) * 1.0
            assert m["full_budget"]["U"] == pytest.approx(float(u_end.mean())), (b, w)
            assert m["full_budget"]["mean_planning_time_s"] == pytest.approx(float(b))


def test_profile_shape_tells_one_dominant_jump_from_many_small_rises():
    from metareason_ros.offline.studies.budget import profile_shape

    T = 10
    jump = np.r_[np.zeros(4), np.full(T - 3, 0.625)]  # one rise of 0.625 at step 4, then flat
    small = np.arange(T + 1) / 16  # ten equal rises of 1/16: the same whole rise
    flat = np.full(T + 1, 0.5)
    s = profile_shape(np.stack([jump, small, flat]))
    assert s["profiles"] == 3 and s["rising_fraction"] == pytest.approx(2 / 3)
    assert s["mean_improvements"] == pytest.approx((1 + 10 + 0) / 3)
    assert s["mean_total_rise"] == pytest.approx(1.25 / 3)
    assert s["mean_largest_rise_share"] == pytest.approx((1.0 + 0.1) / 2)
    assert s["dominant_jump_fraction"] == pytest.approx(1 / 3)  # the jump only
    assert s["largest_rise_t_mean"] == pytest.approx((0.4 + 0.1) / 2)  # argmax: the first rise
    # the whole rise in one step, but under the jump size: not a jump
    assert profile_shape(np.stack([jump * 0.1]))["dominant_jump_fraction"] == 0.0
    assert profile_shape(np.stack([flat]))["mean_largest_rise_share"] is None
    with pytest.raises(ValueError, match="profile_shape"):
        profile_shape(np.zeros((0, 3)))


def _numbers(study):
    """The study without what depends on the run (clock, date, argv, the worker count)."""
    out = dict(study)
    out["meta"] = {k: v for k, v in study["meta"].items()
                   if k not in ("train_seconds", "date", "wall_s", "argv", "workers")}
    return json.loads(json.dumps(out, default=str))


def test_a_process_pool_gives_the_numbers_of_one_process(dataset, study):
    """The stages on two processes (one torch thread each) score exactly what one process does,
    a torch-trained method included."""
    from metareason_ros.offline.studies.budget import budget_study

    kw = dict(budgets=BUDGETS, methods=METHODS + ["dos"], progress=False, seed=0,
              method_opts={"dos": {"epochs": 2, "min_steps": 4, "eval_every": 2}})
    one = budget_study([dataset], workers=1, **kw)
    two = budget_study([dataset], workers=2, **kw)
    assert two["meta"]["workers"] == 2 and one["meta"]["workers"] == 1
    assert _numbers(one) == _numbers(two)
    assert set(one["mean_G"]["0.4"]) >= {"dos", "model_based"}
    for m in METHODS + ["oracle"]:  # adding a method changes no other method's numbers
        assert one["mean_G"]["0.4"][m] == study["mean_G"]["0.4"][m], m


def test_recorded_budget_is_the_identity_and_matches_load_many(dataset):
    """At the recorded budget the derived profiles are the dataset's own, and the sets the study
    trains and tests on are the ones `metareason train` / `evaluate` build (load_many)."""
    from metareason_ros.offline.generation.datasets import load_dataset
    from metareason_ros.offline.training.profilesets import load_many, profile_set

    ds = load_dataset(dataset)
    same = ds.at_budget(0.4, ds.steps)
    np.testing.assert_array_equal(same.costs, ds.costs)
    ref = load_many([dataset], planner="RRTstar")
    for b in BUDGETS:
        mine = profile_set(ds.at_budget(b, ds.steps), None, "RRTstar")
        np.testing.assert_array_equal(mine.workspace_id, ref.workspace_id)
        np.testing.assert_array_equal(mine.held_out, ref.held_out)
        np.testing.assert_array_equal(mine.optimum, ref.optimum)
        np.testing.assert_array_equal(mine.predicted, ref.predicted)
        assert mine.steps == ref.steps and mine.running_time == pytest.approx(b)
        if b == 0.4:
            np.testing.assert_array_equal(mine.costs, ref.costs)
        else:  # a shorter budget: never better than the full one at the same step share
            assert np.all(mine.costs[:, -1] >= ref.costs[:, -1] - 1e-9)
    assert ref.held_out.any() and (~ref.held_out).any()


def test_cli_writes_reports_and_rejects_a_longer_budget(dataset, tmp_path, capsys):
    from metareason_ros.cli.main import main

    js, md, png = tmp_path / "s.json", tmp_path / "s.md", tmp_path / "s.png"
    rc = main(["budget-study", "--data", dataset, "--budgets", "0.2", "0.4", "--methods",
               "fixed_time", "best_fixed_time", "--w", "0.6", "0.2", "--json", str(js),
               "--out", str(md), "--plot", str(png)])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert err.count("budget-study [") == 2  # one line per (budget, planner) stage, no tty
    out = json.loads(js.read_text())
    assert list(out["budgets"]) == ["0.2", "0.4"]
    assert list(out["budgets"]["0.4"]["RRTstar"]) == ["0.6", "0.2"]
    assert "## Budget 0.2 s" in md.read_text() and png.stat().st_size > 5_000
    assert "| RRTstar | 12 |" in md.read_text()  # the profile-shape table

    # the report and plot again from the JSON alone: the same report, nothing trained
    md2, png2 = tmp_path / "again.md", tmp_path / "again.png"
    assert main(["budget-study", "--from-json", str(js), "--out", str(md2), "--plot",
                 str(png2), "--no-progress"]) == 0
    assert md2.read_text() == md.read_text() and png2.stat().st_size > 5_000
    assert "budget-study [" not in capsys.readouterr().err
    (tmp_path / "other.json").write_text('{"budgets": {}}')
    for argv, message in ((["--from-json", str(tmp_path / "other.json")], "not a budget-study"),
                          (["--from-json", str(tmp_path / "none.json")], "cannot read"),
                          (["--budgets", "0.2"], "--data and --json are required")):
        assert main(["budget-study", *argv, "--no-progress"]) == 2
        assert message in capsys.readouterr().err

    rc = main(["budget-study", "--data", dataset, "--budgets", "0.2", "0.8", "--json",
               str(tmp_path / "x.json"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--budgets" in err and "0.8" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "x.json").exists()


def test_k_instances_at_a_budget_are_the_best_of_k_runs_cut_to_it(dataset):
    """``instances=2``: each budget's profiles are the best of 2 runs of a workspace
    (parallel.at_instances) of the runs cut to that budget, scored with the optimum of the
    recorded budget; the study's oracle and timeout utilities are those of the profiles built
    directly that way, one per held-out workspace (2 runs each: one pair)."""
    import dataclasses
    from types import SimpleNamespace

    from metareason_ros.offline.generation.datasets import load_dataset
    from metareason_ros.offline.studies.budget import _per_row, budget_study
    from metareason_ros.offline.studies.instances import at_instances
    from metareason_ros.offline.evaluation.scoring import mean_utilities
    from metareason_ros.offline.training.profilesets import profile_set

    study2 = budget_study([dataset], budgets=(0.2,), methods=["fixed_time"], progress=False,
                          seed=0, instances=2)
    ds = load_dataset(dataset)
    cut = dataclasses.replace(ds.at_budget(0.2, ds.steps), final_cost=ds.final_cost, ok=ds.ok)
    pairs = profile_set(at_instances(cut, 2, 6, 0)[0], None, "RRTstar")
    test = pairs.subset(pairs.held_out)
    held_ws = len(set(test.workspace_id.tolist()))
    assert len(test) == held_ws and study2["meta"]["splits"]["RRTstar"]["test_profiles"] == held_ws
    assert study2["meta"]["instances"] == 2
    for w, cell in study2["budgets"]["0.2"]["RRTstar"].items():
        u = mean_utilities(test, float(w))
        assert cell["methods"]["oracle"]["U"] == pytest.approx(u["oracle"]), w
        u_end = float(w) * test.q_true[:, -1] - (1.0 - float(w))
        assert cell["methods"]["full_budget"]["U"] == pytest.approx(float(u_end.mean())), w
    with pytest.raises(ValueError, match="--instances"):
        budget_study([dataset], budgets=(0.2,), methods=["fixed_time"], progress=False,
                     instances=0)
    # a normaliser's per-run predictions follow the rows by workspace
    full = SimpleNamespace(workspace_id=np.array([3, 3, 5, 5]))
    rows = SimpleNamespace(workspace_id=np.array([5, 3]))
    np.testing.assert_array_equal(_per_row(np.array([1.0, 1.0, 2.0, 2.0]), full, rows), [2, 1])
    assert _per_row(None, full, rows) is None
