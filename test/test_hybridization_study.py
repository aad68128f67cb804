"""offline.studies.hybridization on one held-out published workspace, k = 2, 0.2 s: the hybrid
is a valid path (every state and motion checked by the SpaceInformation, and the product's
exact footprint check) from the start into the goal region, never longer than the best of the
paths it was made from (what OMPL's PathHybridization guarantees: each input is a path of its
graph, new edges only where checkMotion passes, Dijkstra on path length), and the report's
figures exist and are finite."""
import json
import math
import os

import pytest

from metareason_ros.offline.studies import hybridization as hs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(ROOT, "data", "published", "two_passages")
pytestmark = pytest.mark.slow  # real planning runs (about 10 s)


def test_hybrid_is_valid_never_longer_than_its_best_input_and_the_report_is_finite():
    from metareason_ros.offline.generation.datasets import dataset_robot, load_dataset
    from metareason_ros.core.planning.planner import PlanningContext, RunConfig

    ds = load_dataset(DATA)
    (wid,) = hs.select_workspaces(ds, 1, seed=0)
    assert ds.held_out_mask()[ds.workspace_id == wid].all()
    w = ds.workspaces[wid]
    ctx = PlanningContext(ds.workspace(wid), dataset_robot(ds))
    cases, insts = hs.study_workspace(ctx, w["start"], w["goal"], "RRTstar", ks=(2,),
                                      running_time=0.2, checkpoints=(0.5, 1.0), base_seed=7,
                                      optimum=w["best_known_optimum"], keep_paths=True)
    assert [i["seed"] for i in insts] == [7, 8]
    assert all(math.isfinite(i["first_cost"]) and i["cpu_s"] >= 0.2 for i in insts)
    assert {(c["variant"], c["checkpoint"]) for c in cases} == \
        {(v, f) for v in hs.VARIANTS for f in (0.5, 1.0)}
    start, goal = ctx._state(w["start"]), ctx._state(w["goal"])
    for c in cases:
        hyb, inputs = c["_hybrid"], c["_inputs"]
        assert c["inputs"] == len(inputs) == 2
        n = hyb.getStateCount()
        assert n >= 2
        assert all(ctx.si.isValid(hyb.getState(i)) for i in range(n))
        assert all(ctx.si.checkMotion(hyb.getState(i), hyb.getState(i + 1))
                   for i in range(n - 1))
        assert ctx.cspace.path_free(hs.poses(hyb))
        assert c["valid_si"] and c["valid_exact"]
        assert ctx.si.distance(hyb.getState(0), start()) < 1e-9
        assert ctx.si.distance(hyb.getState(n - 1), goal()) <= RunConfig().goal_tolerance
        # never longer than the best input (the pool's answer), and what it reports is its length
        best = min(p.length() for p in inputs)
        assert c["min_cost"] == pytest.approx(best)
        assert c["hybrid_cost"] == pytest.approx(hyb.length())
        assert c["hybrid_cost"] <= best + 1e-6
        assert 0.0 <= c["hybrid_cpu_s"] < 1.0
        assert c["simplified_min_cost"] <= best + 1e-6 and c["simplified_valid_si"]
        assert c["hybrid_simplified_cost"] <= c["hybrid_cost"] + 1e-6
    for c in cases:
        c.update(env="two_passages", workspace=wid)
    gains = {"two_passages": hs.dataset_gains(ds, ["RRTstar"], [1, 2])}
    report = hs.build_report({"command": "test"}, cases, insts, gains, [], 0.2)
    text = json.dumps(report, allow_nan=False)  # NaN / inf written as null, none left
    assert '"_hybrid"' not in text and '"_inputs"' not in text
    head = report["headline"]["RRTstar"]["2"]
    assert set(head) == set(hs.VARIANTS)
    for row in head.values():
        for key in ("mean_rel_improvement", "share_improved", "hybrid_cpu_s_mean",
                    "hybrid_cpu_s_p95", "dataset_gain_per_0.1s_at_0.9_1",
                    "best_simplified_rel_improvement", "simplify_cpu_s_mean"):
            assert isinstance(row[key], float) and math.isfinite(row[key]), key
        assert row["mean_rel_improvement"] >= -1e-9 and 0 <= row["share_improved"] <= 1
        assert set(row["dU"]) == {"0.8", "0.6", "0.4", "0.2"}
        assert all(math.isfinite(v) for v in row["dU"].values())
        assert "worth_s" in row and "late_planning_gain_per_0.1s" in row  # null: no late gain
    cell = report["by_checkpoint"]["RRTstar"]["2"]["parallelplan"]["1"]
    assert cell["cases"] == 1 and cell["share_valid_si"] == 1.0 and cell["share_worse"] == 0.0


def test_arguments_are_checked():
    args = hs.parse_args(["--k", "4", "2", "2", "--workspaces", "1"])
    assert args.k == [2, 4] and args.workspaces == 1
    with pytest.raises(SystemExit):
        hs.parse_args(["--checkpoints", "1.5"])
    with pytest.raises(Exception):
        hs.parse_args(["--planners", "NoSuchPlanner"])
