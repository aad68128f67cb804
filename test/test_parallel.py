"""The best-of-k profile of k planner instances, on hand-made profiles."""
import dataclasses
import math

import numpy as np
import pytest

from metareason_ros.offline.generation.datasets import ProfileDataset, scoring_optimum
from metareason_ros.offline.studies.instances import (at_instances, best_of_k, draw_groups,
                                                     group_optimum, instance_groups, targets)

INF = math.inf


def test_two_runs_aligned_on_the_time_since_the_request():
    # T = 4, R = 1 s: steps of 0.25 s. B's first solution comes one step after A's.
    costs = np.array([[10, 10, 8, 8, 8], [9, 7, 7, 6, 6]], float)
    out, first, shift = best_of_k(costs, [0.1, 0.35], 1.0, [[0, 1]])
    assert out[0].tolist() == [10, 9, 7, 7, 6]
    assert first.tolist() == [0.1]
    assert shift.tolist() == [[0, 1]]
    # the order of the members does not matter
    out2, first2, _ = best_of_k(costs, [0.1, 0.35], 1.0, [[1, 0]])
    assert out2.tolist() == out.tolist() and first2.tolist() == first.tolist()


def test_a_sample_is_credited_only_once_it_was_taken():
    # B's first solution 0.4 of a step after A's: at A's step i, B's last sample is its step
    # i - 1 (taken 0.6 of a step earlier), never its step i (taken 0.4 of a step later)
    costs = np.array([[10, 10, 10, 10, 10], [9, 8, 7, 6, 5]], float)
    out, _, shift = best_of_k(costs, [0.0, 0.1], 1.0, [[0, 1]])
    assert shift.tolist() == [[0, 1]]
    assert out[0].tolist() == [10, 9, 8, 7, 6]


def test_the_first_solver_starts_the_profile_and_the_later_one_starts_inf():
    costs = np.array([[5, 5, 5, 4, 4], [9, 9, 3, 3, 3]], float)
    # B solved first (0.0 s), A 0.5 s (two steps) later
    out, first, shift = best_of_k(costs, [0.5, 0.0], 1.0, [[0, 1]])
    assert first.tolist() == [0.0]
    assert shift.tolist() == [[2, 0]]
    assert out[0].tolist() == [9, 9, 3, 3, 3]  # A's 5 at step 2 loses to B's 3


def test_k1_is_the_run_itself():
    rng = np.random.default_rng(0)
    costs = np.minimum.accumulate(rng.uniform(1, 10, (5, 9)), axis=1)
    fst = rng.uniform(0, 1, 5)
    out, first, shift = best_of_k(costs, fst, 2.0, np.arange(5)[:, None])
    assert np.array_equal(out, costs)
    assert np.array_equal(first, fst)
    assert (shift == 0).all()


def test_failed_runs_are_inf_and_a_group_without_a_solution_has_no_profile():
    costs = np.array([[4, 3, 3], [np.nan] * 3, [np.nan] * 3], float)
    fst = np.array([0.2, np.nan, np.nan])
    out, first, shift = best_of_k(costs, fst, 1.0, [[0, 1], [1, 2]])
    assert out[0].tolist() == [4, 3, 3] and first[0] == 0.2
    assert shift[0].tolist() == [0, -1]
    assert np.isnan(out[1]).all() and np.isnan(first[1])


def test_never_above_any_member_and_non_increasing():
    rng = np.random.default_rng(3)
    costs = np.minimum.accumulate(rng.uniform(1, 10, (4, 21)), axis=1)
    fst = rng.uniform(0, 0.3, 4)
    groups = np.array(list(draw_groups(4, 2, 6, rng)))
    out, first, shift = best_of_k(costs, fst, 1.0, groups)
    assert (np.diff(out, axis=1) <= 0).all()
    for g, rows in enumerate(groups):
        lead = rows[np.argmin(fst[rows])]
        assert first[g] == fst[lead]
        for m, sh in zip(rows, shift[g]):  # at most each member's profile, shifted
            assert (out[g, sh:] <= costs[m, :21 - sh]).all()
        assert shift[g].min() == 0


def test_bad_input_names_the_problem():
    with pytest.raises(ValueError, match="running_time"):
        best_of_k(np.ones((1, 3)), [0.0], 0.0, [[0]])
    with pytest.raises(ValueError, match="first_solution_time"):
        best_of_k(np.ones((2, 3)), [0.0], 1.0, [[0]])
    with pytest.raises(ValueError, match="k = 0"):
        draw_groups(4, 0, 6, np.random.default_rng(0))


def test_groups_every_combination_or_a_seeded_draw():
    all_pairs = draw_groups(4, 2, 6, np.random.default_rng(0))
    assert all_pairs.tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    assert draw_groups(4, 4, 6, np.random.default_rng(0)).tolist() == [[0, 1, 2, 3]]
    assert draw_groups(4, 1, 6, np.random.default_rng(0)).tolist() == [[0], [1], [2], [3]]
    assert draw_groups(3, 4, 6, np.random.default_rng(0)).shape == (0, 4)
    a = draw_groups(10, 3, 5, np.random.default_rng(7))
    b = draw_groups(10, 3, 5, np.random.default_rng(7))
    assert np.array_equal(a, b)  # deterministic for a seed
    assert a.shape == (5, 3)
    assert len({tuple(r) for r in a.tolist()}) == 5  # no group twice
    assert all(len(set(r)) == 3 for r in a.tolist())  # no run twice within a group
    draws = {tuple(map(tuple, draw_groups(10, 3, 5, np.random.default_rng(s)).tolist()))
             for s in range(5)}
    assert len(draws) > 1  # the seed matters


def test_groups_stay_within_a_workspace_and_planner():
    wid = np.array([0, 0, 0, 0, 1, 1, 1, 1, 0, 0])
    pl = np.array(["A"] * 8 + ["B"] * 2)
    g = instance_groups(wid, pl, 2, max_groups=6, seed=1)
    assert len(g) == 6 + 6 + 1
    for rows in g:
        assert len(set(wid[rows])) == 1 and len(set(pl[rows])) == 1
        assert rows[0] != rows[1]
    assert np.array_equal(g, instance_groups(wid, pl, 2, max_groups=6, seed=1))
    assert len(instance_groups(wid, pl, 4, max_groups=6)) == 2  # B has only 2 runs


def test_group_optimum_leaves_out_the_whole_group():
    ref = np.array([10.0] * 4 + [20.0])
    final = np.array([12.0, 9.0, 8.0, 11.0, 19.0])
    ok = np.array([True, True, True, True, True])
    wid = np.array([0, 0, 0, 0, 1])
    out = group_optimum(ref, final, ok, wid, [[1, 2], [0, 3], [4, 4]])
    assert out.tolist() == [10.0, 8.0, 20.0]
    ok[2] = False
    assert group_optimum(ref, final, ok, wid, [[0, 3]]).tolist() == [9.0]


def _dataset(seed=0, n_ws=3, runs=4, steps=10):
    rng = np.random.default_rng(seed)
    n = n_ws * runs
    costs = np.minimum.accumulate(rng.uniform(5, 10, (n, steps + 1)), axis=1)
    wid = np.repeat(np.arange(n_ws), runs)
    ok = np.ones(n, bool)
    ok[1] = False
    costs[1] = np.nan
    fst = np.where(ok, rng.uniform(0, 0.2, n), np.nan)
    final = np.where(ok, costs[:, -1], np.nan)
    workspaces = {i: {"reference_optimum": 5.5 + 0.1 * i} for i in range(n_ws)}
    opt = scoring_optimum(wid, final, ok, workspaces)
    return ProfileDataset(
        costs=costs, times=np.tile(np.linspace(0, 1, steps + 1), (n, 1)), ok=ok,
        status=np.where(ok, "ok", "no_solution").astype(object), workspace_id=wid,
        run_seed=np.arange(n), first_solution_time=fst, final_cost=final, optimum=opt,
        distribution=np.full(n, "d", dtype=object), planner=np.full(n, "RRTstar",
                                                                    dtype=object),
        steps=steps, running_time=1.0, spec={}, workspaces=workspaces)


def test_at_instances_k1_is_the_dataset_and_k2_its_pairs():
    ds = _dataset()
    one, groups = at_instances(ds, 1)
    keep = ds.ok
    assert groups[:, 0].tolist() == np.flatnonzero(keep).tolist()
    assert np.array_equal(one.costs, ds.costs[keep])
    assert np.array_equal(one.optimum, ds.optimum[keep])  # scoring_optimum's leave-one-out
    assert np.array_equal(one.first_solution_time, ds.first_solution_time[keep])
    two, groups = at_instances(ds, 2)
    assert len(two.costs) == 3 * 6  # every pair, the one with the failed run included
    assert np.all(np.isfinite(two.costs))
    assert two.ok.all() and set(two.status.tolist()) == {"ok"}
    for r, rows in enumerate(groups):
        lead = rows[np.nanargmin(ds.first_solution_time[rows])]
        assert two.first_solution_time[r] == ds.first_solution_time[lead]
        assert (two.costs[r] <= ds.costs[lead]).all()
        assert two.workspace_id[r] == ds.workspace_id[rows[0]]
    four, groups = at_instances(ds, 4)
    assert len(four.costs) == 3
    # scored with the reference alone: the group holds every run of the workspace
    assert four.optimum.tolist() == [5.5, 5.6, 5.7]
    bad = dataclasses.replace(ds, ok=np.zeros(len(ds.ok), bool),
                              first_solution_time=np.full(len(ds.ok), np.nan))
    with pytest.raises(ValueError, match="no \\(workspace, planner\\) has 2 runs"):
        at_instances(bad, 2)


def test_targets():
    s = {"mean_U": {"1": {"dos_shipped": 0.19, "fixed_time": 0.17},
                    "2": {"dos_shipped": 0.23, "fixed_time": 0.19}},
         "mean_G": {"4": {"oracle": 1.0, "dos": 0.31, "fixed_time": 0.0}}}
    t = targets(s)
    assert t["U_gain_k2_dos_shipped"]["met"] and not t["U_gain_k2_fixed_time"]["met"]
    assert t["max_G_k4"]["method"] == "dos" and t["max_G_k4"]["met"]


@pytest.mark.parametrize("argv, message", [
    (["--train-opt", "dos.members"], "[K:]METHOD.KEY=VALUE"),
    (["--train-opt", "0:dos.members=2"], "must be an instance count"),
    (["--train-opt", "four:dos.members=2"], "must be an instance count"),
    (["--train-opt", "rnn.members=2"], "not a retrained method"),
    (["--train-opt", "dos.members=two"], "must be a number"),
    (["--data", "no/such/dir"], "--data: no/such/dir is not a directory"),
    (["--models", "no/such/models"], "--models: no/such/models has no policies/"),
    (["--from-json", "no/such.json"], "--from-json: cannot read"),
])
def test_cli_errors_name_the_option(argv, message, capsys):
    from metareason_ros.cli.main import main

    assert main(["parallel-study", *argv, "--no-progress"]) == 2
    assert message in capsys.readouterr().err


def test_train_opts_for_every_k_and_for_one_k():
    from metareason_ros.cli.parallel_study import _train_opts
    from metareason_ros.offline.studies.instances import opts_for_k, split_method_opts

    got = _train_opts(["dos.members=2", "4:dos.min_steps=1000", "4:dos.members=3",
                       "2:model_based.alpha=0.5"], ["dos", "model_based"])
    assert got == {"dos": {"members": 2}, 4: {"dos": {"min_steps": 1000, "members": 3}},
                   2: {"model_based": {"alpha": 0.5}}}
    common, per_k = split_method_opts(got)
    assert common == {"dos": {"members": 2}}
    assert opts_for_k(common, per_k, 1) == {"dos": {"members": 2}}
    assert opts_for_k(common, per_k, 4) == {"dos": {"members": 3, "min_steps": 1000}}
    assert opts_for_k(common, per_k, 2) == {"dos": {"members": 2},
                                            "model_based": {"alpha": 0.5}}
    assert common == {"dos": {"members": 2}}  # merging copies, never edits the common ones
    with pytest.raises(ValueError, match="neither a method name nor a k"):
        split_method_opts({2.0: {}})


def test_instances_model_dirs_lists_the_sets_by_k(tmp_path):
    from metareason_ros.core.models import instances_model_dirs

    base = str(tmp_path)
    assert instances_model_dirs(base) == {}
    for k in ("2", "4"):
        (tmp_path / "instances" / k / "policies").mkdir(parents=True)
    (tmp_path / "instances" / "x").mkdir()  # not a k
    (tmp_path / "instances" / "3").mkdir()  # no policies/: not a set
    assert instances_model_dirs(base) == {2: str(tmp_path / "instances" / "2"),
                                          4: str(tmp_path / "instances" / "4")}


def test_on_a_published_dataset_k1_is_its_runs_and_k2_never_worse():
    import os

    from metareason_ros.offline.generation.datasets import load_dataset

    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        "data", "published", "rooms")
    ds = load_dataset(path)
    one, groups = at_instances(ds, 1)
    ok = ds.ok
    assert np.array_equal(one.costs, ds.costs[ok])
    assert np.array_equal(one.optimum, ds.optimum[ok])
    two, groups = at_instances(ds, 2, seed=2021)
    failed = {}
    for w, pl in zip(ds.workspace_id[~ds.ok], ds.planner[~ds.ok]):
        failed[(w, pl)] = failed.get((w, pl), 0) + 1
    both_failed = sum(math.comb(n, 2) for n in failed.values())  # no profile: dropped
    n_pairs = len(set(zip(ds.workspace_id.tolist(), ds.planner.tolist())))
    assert len(two.costs) == 6 * n_pairs - both_failed
    lead = groups[np.arange(len(groups)), np.argmin(np.where(
        ds.ok[groups], ds.first_solution_time[groups], np.inf), axis=1)]
    assert (two.costs <= ds.costs[lead]).all()  # never above the first solver's own profile
    assert (two.first_solution_time <= np.nanmin(ds.first_solution_time[groups], axis=1)).all()
    ref = np.array([ds.workspaces[int(w)]["reference_optimum"] for w in two.workspace_id])
    assert (two.optimum <= ref).all()
    # leaving out both runs of a pair can only raise the optimum above the single runs' one
    assert (two.optimum >= ds.optimum[groups].min(axis=1) - 1e-9).all()


def _cell(mean, diff, ci):
    return {"mean": mean, "diff_fixed_time": diff, "diff_fixed_time_ci": ci}


def test_ship_writes_through_the_gate_and_only_what_beats_the_single_run_model(tmp_path):
    import json
    import os
    import shutil

    from metareason_ros.offline.studies.instances import ship_model_sets as ship
    from metareason_ros.core.modelfiles import read_manifest

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    src = tmp_path / "out" / "2" / "policies" / "RRTstar"
    src.mkdir(parents=True)
    for m in ("fixed_time", "best_fixed_time", "dos", "model_based"):
        shutil.copy(os.path.join(root, "models", "policies", "RRTstar", f"{m}.npz"), src)
    cells = {w: {"fixed_time": _cell(0.30, 0.0, 0.0),
                 "best_fixed_time": _cell(0.25, -0.05, 0.01),  # below fixed time: refused
                 "dos": _cell(0.33, 0.03, 0.01), "dos_shipped": _cell(0.32, 0.02, 0.01),
                 "model_based": _cell(0.31, 0.01, 0.01),
                 "model_based_shipped": _cell(0.32, 0.02, 0.01)}
             for w in ("0.8", "0.2")}
    study = {"meta": {"models_out": str(tmp_path / "out"), "max_groups": 6,
                      "train_groups": 2, "groups_per_workspace": {"2": 6.0}, "seed": 2021},
             "instances": {"1": {}, "2": {"RRTstar": {"cells": cells, "training": {
                 "dos": {}, "model_based": {}}}}}}
    dest = tmp_path / "instances"
    stale = dest / "2" / "policies" / "RRTstar" / "model_based.npz"
    stale.parent.mkdir(parents=True)
    shutil.copy(src / "model_based.npz", stale)  # an earlier run's file
    checks = tmp_path / "checks.json"
    said = []
    rows = ship(study, str(dest), "parallel.json", checks=str(checks), log=said.append)
    written = {r["method"]: r["written"] for r in rows}
    assert written["fixed_time"] and written["dos"]
    assert written["best_fixed_time"] is None and "refused by the gate" in [
        r for r in rows if r["method"] == "best_fixed_time"][0]["why"]
    assert written["model_based"] is None and not stale.exists()
    assert said and "best_fixed_time" in said[0]
    man = read_manifest(str(dest / "2" / "policies" / "RRTstar" / "dos.npz"))
    assert man["held_out"]["passed"] and len(man["held_out"]["cells"]) == 2
    assert man["instances"]["k"] == 2 and man["instances"]["held_out_U"] == pytest.approx(0.33)
    gate = json.load(open(checks))["gate"]
    assert sorted(os.path.basename(k) for k in gate) == ["dos.npz", "fixed_time.npz"]


def test_training_record_reads_the_manifests_validation_and_steps():
    from metareason_ros.offline.studies.instances import _training_record

    man = {"validation": {"G_vs_best_fixed_time": 0.31, "profiles": 1475},
           "params": {"steps_run": 560, "members": 4}}
    assert _training_record(man) == {"validation_G_best_fixed_time": 0.31, "steps_run": 560}
    assert _training_record({"validation": {"utility": {"0.8": 0.5}}, "params": {}}) == {}
    assert _training_record({}) == {}


def test_the_shipped_report_is_what_its_json_renders():
    """reports/parallel.md is markdown() of reports/parallel.json, the retrained models'
    validation record included (the figures the training options were chosen on)."""
    import json
    import os

    from _scripts import ROOT
    from metareason_ros.offline.studies.instances import markdown

    with open(os.path.join(ROOT, "reports", "parallel.json"), encoding="utf-8") as f:
        study = json.load(f)
    with open(os.path.join(ROOT, "reports", "parallel.md"), encoding="utf-8") as f:
        shipped = f.read()
    assert markdown(study) + "\n" == shipped
    assert "## Retrained models" in shipped
    for k in ("2", "4"):
        for st in study["instances"][k].values():
            assert "validation_G_best_fixed_time" in st["training"]["dos"], k
