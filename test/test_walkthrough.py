"""The README's walk-through for a user's own map, at tiny sizes: generate -> train -> evaluate ->
run the nodes with the new models. Every step is the real command in a subprocess."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

CLI = [sys.executable, "-m", "metareason_ros.cli.main"]


def _run(args, env, timeout=600):
    r = subprocess.run(CLI + args, capture_output=True, text=True, env=env, timeout=timeout)
    assert r.returncode == 0, \
        f"metareason {' '.join(args)}\n{r.stdout[-2500:]}\n{r.stderr[-2500:]}"
    return r.stdout


# A 0.5 x 0.4 m robot (the README's example footprint)
FOOTPRINT = ["-0.25", "-0.2", "0.25", "-0.2", "0.25", "0.2", "-0.25", "0.2"]


def building_map(tmp_path):
    """A 16 x 12 m office at 5 cm cells (map_server's usual size): 15 cm walls, a dividing wall
    with a 0.9 m and a 1.5 m door, a room wall with a 1 m door, a table."""
    from PIL import Image

    h, w = 240, 320
    img = np.full((h, w), 254, np.uint8)
    img[:3], img[-3:], img[:, :3], img[:, -3:] = 0, 0, 0, 0
    img[:, 158:161] = 0
    img[30:48, 158:161] = 254
    img[190:220, 158:161] = 254
    img[120:123, :158] = 0
    img[120:123, 60:80] = 254
    img[40:80, 220:260] = 0
    Image.fromarray(img).save(tmp_path / "building.pgm")
    (tmp_path / "building.yaml").write_text(
        "image: building.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return str(tmp_path / "building.yaml")


def _check_evaluation(rep, data, models):
    """Step 3's report holds what the library computes on the same held-out profiles: their
    counts, the oracle's mean utility (the best stop of each profile), and the utility of the
    model file step 2 wrote, which no method may beat the oracle on."""
    from metareason_ros.offline.evaluation.scoring import mean_utilities, policy_utility
    from metareason_ros.offline.training.profilesets import load_many
    from metareason_ros.core.policies.registry import load_policy_for

    profiles = load_many([data], planner="RRTstar", normaliser="geodesic", model_dir=models)
    test = profiles.subset(profiles.held_out)
    assert rep["normaliser"] == "geodesic" and rep["w"] == [0.8]
    assert rep["test"]["RRTstar"] == {"test_profiles": len(test), "test_workspaces": 2,
                                      "training_profiles": int((~profiles.held_out).sum())}
    cell = rep["table3"]["RRTstar"]["0.8"]
    assert set(cell) == {"oracle", "model_based", "random"}
    assert all(r["n"] == len(test) == 6 for r in cell.values()), cell
    assert cell["oracle"]["mean"] == pytest.approx(mean_utilities(test, 0.8)["oracle"])
    policy = load_policy_for(os.path.join(models, "policies"), "model_based", "RRTstar")
    assert cell["model_based"]["mean"] == pytest.approx(policy_utility(policy, test, 0.8))
    assert cell["oracle"]["mean"] >= max(cell["model_based"]["mean"], cell["random"]["mean"])
    assert 0 <= cell["model_based"]["mean_stop_step"] <= 50


def test_own_map_generate_train_evaluate_run(tmp_path):
    env = dict(os.environ)  # conftest: localhost discovery, a domain id of this run
    yaml_path = building_map(tmp_path)
    data, models = str(tmp_path / "data"), str(tmp_path / "models")
    _run(["generate", "--env", f"map:{yaml_path}", "--planner", "RRTstar", "--workspaces", "6",
          "--runs-per-workspace", "3", "--running-time", "0.3", "--steps", "50",
          "--reference-planners", "RRTstar", "--reference-time", "0.6", "--seed", "4",
          "--footprint", *FOOTPRINT, "--no-progress", "--out", data], env)  # seed 4: 2 of the
    # 6 problems fall in the held-out 20% (the split is a hash of map, start and goal)
    from metareason_ros.offline.generation.datasets import dataset_robot, load_dataset

    ds = load_dataset(data)
    assert dataset_robot(ds).flat() == [float(v) for v in FOOTPRINT]
    # the poses were drawn for the small robot: through the building, metres apart; problem 2
    # goes through a door (its geodesic is ~30% longer than the straight line)
    w = ds.workspaces[2]
    assert 3.0 < np.hypot(w["goal"][0] - w["start"][0], w["goal"][1] - w["start"][1]) < 20.0
    assert np.isfinite(ds.final_cost).all() and (ds.final_cost < 40.0).all()
    _run(["train", "--method", "model_based", "--data", data, "--out",
          os.path.join(models, "policies", "RRTstar", "model_based.npz"), "--seed", "0",
          "--quick"], env)
    report = tmp_path / "eval.json"
    _run(["evaluate", "--data", data, "--models", models, "--w", "0.8", "--normaliser",
          "geodesic", "--json", str(report), "--out", str(tmp_path / "eval.md")], env)
    _check_evaluation(json.loads(report.read_text()), data, models)
    out = _run(["demo", "--map", yaml_path, "--start", *map(str, w["start"]), "--goal",
                *map(str, w["goal"]), "--model-dir", models, "--policy", "model_based",
                "--normaliser", "geodesic", "--footprint", *FOOTPRINT, "--running-time", "0.5",
                "--steps", "50", "--json", "--out", str(tmp_path / "demo.png")], env,
               timeout=300)
    result = json.loads(out.strip().splitlines()[-1])
    assert result.get("policy") == "model_based", result
    # the meta-reasoner's normaliser predicted the small robot's optimum (with the L shape's
    # 6 m disc it would find no route through 1 m doors and fall back to the straight line)
    assert result["normaliser"] == "geodesic" and result["path_length_m"] > 0, result
    from metareason_ros.core.normalise.named import load_normaliser
    from metareason_ros.core.world.robot import Robot

    problem = (ds.workspace(2), tuple(w["start"]), tuple(w["goal"]))
    small = load_normaliser("geodesic", robot=Robot.from_flat(FOOTPRINT)).predict(*problem)
    line = float(np.hypot(w["goal"][0] - w["start"][0], w["goal"][1] - w["start"][1]))
    assert small > 1.1 * line, (small, line)  # the door's detour: not the straight line
    assert abs(result["predicted_optimum"] - small) < 1e-3 * small, (result, small)
    assert small <= 1.05 * result["final_cost"], (result, small)
    assert (tmp_path / "demo.png").stat().st_size > 0
