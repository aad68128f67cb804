"""`metareason reproduce --quick`: the whole pipeline end to end (generate, train every method and
the CNN, evaluate, report), and every table and picture it promises exists and is consistent."""
import json
import os
import subprocess
import sys

from metareason_ros.cli.reproduce import (EXPECTED_FILES, PREDICTOR_ENVS, SIZES, TRAINING_ENVS,
                                          checks)
from metareason_ros.core.datasets import read_manifest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_published_sizes_are_the_committed_datasets():
    """`metareason reproduce` and scripts/generate_datasets.sh name the sizes of the committed
    datasets, so both reuse them (a smaller number is refused, a larger one regenerates)."""
    s = SIZES["published"]
    script = open(os.path.join(ROOT, "scripts", "generate_datasets.sh")).read()
    assert f'WS_DEFAULT={s["workspaces"]}\n' in script
    per_env = " ".join(f"[{e}]={n}" for e, n in sorted(s["workspaces_per_env"].items()))
    assert f"declare -A WS_PER_ENV=({per_env})" in script
    assert f'PWS="${{4:-{s["pred_workspaces"]}}}"' in script
    assert f'RUNS="${{3:-{s["runs"]}}}"' in script
    for env in TRAINING_ENVS + PREDICTOR_ENVS:
        m = read_manifest(os.path.join(ROOT, "data", "published", env))
        want = (s["workspaces_per_env"].get(env, s["workspaces"]) if env in TRAINING_ENVS
                else s["pred_workspaces"])
        assert m["status"] == "complete" and m["spec"]["workspaces"] == want, env
        assert m["counts"]["workspaces"] == want, env


def test_dataset_sizes_counts_the_committed_datasets_as_the_readme_says():
    """scripts/dataset_sizes.py on the committed data: counts that add up, an exit status that
    says whether the targets are met, and the README's ranges are its numbers."""
    import re

    r = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "dataset_sizes.py"),
                        "--data", os.path.join(ROOT, "data", "published")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode in (0, 1), r.stderr[-2000:]
    result = json.loads(r.stdout)
    assert set(result["distributions"]) == set(TRAINING_ENVS)
    train, held = [], []
    for env, d in result["distributions"].items():
        spec = read_manifest(os.path.join(ROOT, "data", "published", env))["spec"]
        runs = spec["runs_per_workspace"]
        assert d["held_out_workspaces_all"] <= d["workspaces"], env
        for planner, row in d["planners"].items():
            assert row["training_profiles"] + row["held_out_profiles"] <= d["workspaces"] * runs
            assert 0 < row["held_out_workspaces"] <= d["held_out_workspaces_all"]
            assert row["meets"] == all(row[k] >= v for k, v in result["targets"].items())
            train.append(row["training_profiles"])
            held.append(row["held_out_profiles"])
    assert (r.returncode == 0) == result["meets"] == all(
        d["meets"] for d in result["distributions"].values())
    readme = open(os.path.join(ROOT, "README.md")).read()
    m = re.search(r"per \(distribution, planner\) (\d+)-(\d+) training and (\d+)-(\d+) held-out",
                  readme)
    assert m, "README: the per-(distribution, planner) sizes sentence is gone"
    assert [int(x) for x in m.groups()] == [min(train), max(train), min(held), max(held)]


def test_reproduce_quick_end_to_end(tmp_path):
    out = tmp_path / "reports"
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    r = subprocess.run([sys.executable, "-m", "metareason_ros.cli.main", "reproduce", "--quick",
                        "--out", str(out)], capture_output=True, text=True, env=env,
                       timeout=1500)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for f in EXPECTED_FILES:
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    result = checks(str(out))
    assert result["ok"], result["failures"]
    assert result["cells"] == 12  # 3 planners x 4 w
    assert json.load(open(out / "checks.json"))["ok"]
    report = (out / "REPORT.md").read_text()
    for heading in ("Table I", "Table II", "Table III"):
        assert heading in report
    # the models it trained are real model files the node can load
    from metareason_ros.core.normalisers import load_normaliser
    from metareason_ros.core.policies import load_policy_for

    models = out / "models"
    assert load_normaliser("cnn", str(models)).predict is not None
    # its manifest names the distribution of every dataset it learned from
    cnn_data = json.load(open(models / "normaliser" / "cnn.json"))["training_data"]
    assert {d["env"] for d in cnn_data} >= {"two_passages", "forest", "maze", "bugtrap", "rooms"}
    for planner in ("RRTstar", "PRMstar", "LazyPRMstar"):
        for method in ("model_based", "mlp", "rnn", "dos", "fixed_time", "best_fixed_time"):
            load_policy_for(str(models), method, planner, 0.8)

    # the ceiling study on the same data: rules fitted on the held-out profiles themselves.
    # The in-sample best fixed time maximises mean held-out utility over all fixed steps, so
    # it is at least every fixed-step rule trained elsewhere, in every cell.
    ceiling_out = tmp_path / "ceiling"
    dirs = [str(out / "data" / e) for e in ("two_passages", "forest", "maze", "bugtrap", "rooms")]
    r = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "ceiling.py"), "--data",
                        *dirs, "--models", str(models), "--planner", "RRTstar", "--fractions",
                        "0.5", "--out", str(ceiling_out)], capture_output=True, text=True,
                       env=env, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    study = json.load(open(str(ceiling_out) + ".json"))
    cells = study["results"]["RRTstar"]["cells"]
    assert set(cells) == {"0.8", "0.6", "0.4", "0.2"}
    for w, rows in cells.items():
        for col in ("dos@test", "dos@test/gt", "model_based@test", "dos@0.5"):
            assert rows[col]["mean"] <= rows["oracle"]["mean"] + 1e-9, (w, col)
        for fixed in ("fixed_time", "best_fixed_time"):
            assert rows["best_fixed_time@test"]["mean"] >= rows[fixed]["mean"] - 1e-9, (w, fixed)
    assert "| **mean G** |" in (tmp_path / "ceiling.md").read_text()
