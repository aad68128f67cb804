"""`metareason reproduce --quick`: the whole pipeline end to end (generate, train every method and
the CNN, evaluate, report), and every table and picture it promises exists and is consistent."""
import json
import os
import subprocess
import sys

from metareason_ros.offline.reproduction import (EXPECTED_FILES, PREDICTOR_ENVS, SIZES,
                                                 TRAINING_ENVS, checks)
from metareason_ros.offline.generation.datasets import read_manifest
from metareason_ros.core.modelfiles import read_manifest as read_policy_manifest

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


def test_dataset_sizes_counts_the_committed_datasets_as_the_docs_say():
    """offline.generation.dataset_sizes on the committed data: counts that add up, an exit
    status that says whether the targets are met, and the ranges docs/results.md quotes are its
    numbers."""
    import re

    r = subprocess.run([sys.executable, "-m", "metareason_ros.offline.generation.dataset_sizes",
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
    # the results page (docs/results.md, linked from the README) quotes these ranges
    text = " ".join(open(os.path.join(ROOT, "docs", "results.md")).read().split())
    m = re.search(r"per \(distribution, planner\) ([\d,]+)-([\d,]+) training and ([\d,]+)-"
                  r"([\d,]+) held-out", text)
    assert m, "docs/results.md: the per-(distribution, planner) sizes sentence is gone"
    assert [int(x.replace(",", "")) for x in m.groups()] == \
        [min(train), max(train), min(held), max(held)]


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
    # the models it trained are real model files the node loads (its own loader: no fallback
    # to a built-in stand-in), and the CNN predicts a held-out problem of the quick data
    import math

    from metareason_ros.offline.generation.datasets import load_dataset
    from metareason_ros.core.normalise.normalisers import StraightLine
    from metareason_ros.core.models import load_normaliser, load_policy

    models = out / "models"
    cnn = load_normaliser("cnn", model_dir=str(models))
    assert cnn.name == "cnn" and not cnn.fallback
    ds = load_dataset(str(out / "data" / "two_passages"))
    held = ds.held_out_mask()
    wid = int(ds.workspace_id[held][0] if held.any() else ds.workspace_id[0])
    problem = (ds.workspace(wid), tuple(ds.workspaces[wid]["start"]),
               tuple(ds.workspaces[wid]["goal"]))
    predicted = cnn.obj.predict(*problem)
    assert math.isfinite(predicted) and predicted >= 0.9 * StraightLine().predict(*problem)
    # its manifest names the distribution of every dataset it learned from
    cnn_data = json.load(open(models / "normaliser" / "cnn.json"))["training_data"]
    assert {d["env"] for d in cnn_data} >= {"two_passages", "forest", "maze", "bugtrap", "rooms"}
    # every trained file went through the gate: shipped with its record, or refused by name
    gate = json.load(open(out / "checks.json"))["gate"]
    candidates = out / "candidates" / "policies"
    for planner in ("RRTstar", "PRMstar", "LazyPRMstar"):
        for method in ("model_based", "mlp", "rnn", "dos", "fixed_time", "best_fixed_time"):
            assert (candidates / planner / f"{method}.npz").is_file(), (planner, method)
            shipped = models / "policies" / planner / f"{method}.npz"
            outcome = next(o for k, o in gate.items()
                           if k.endswith(os.path.join("policies", planner, f"{method}.npz")))
            if outcome["shipped"]:
                loaded = load_policy(method, planner=planner, w=0.8, model_dir=str(models))
                assert loaded.name == method and not loaded.fallback, (planner, method)
                assert json.dumps(read_policy_manifest(str(shipped))["held_out"])
            else:  # refused: not written, and the message names the cell
                assert not shipped.exists() and outcome["cells_below_fixed_time"]
                assert outcome["cells_below_fixed_time"][0] in outcome["message"]
        assert (models / "policies" / planner / "fixed_time.npz").is_file()

    # the Table III report reproduce writes from a JSON (--only gate) is evaluate's own
    from metareason_ros.offline.reports import table3_markdown

    ev = json.load(open(out / "table3.json"))
    assert table3_markdown(ev)[0] == (out / "table3.md").read_text()
    # a refused file has no row in Table III; its rows from the candidates' evaluation are kept
    # apart, as not shipped
    apart = (ev.get("not_shipped") or {}).get("table3", {})
    for o in gate.values():
        if not o["shipped"]:
            for rows in ev["table3"][o["planner"]].values():
                assert o["method"] not in rows, o["message"]
            assert all(o["method"] in rows for rows in apart[o["planner"]].values()), o

    # the ceiling study on the same data: rules fitted on the held-out profiles themselves.
    # The in-sample best fixed time maximises mean held-out utility over all fixed steps, so
    # it is at least every fixed-step rule trained elsewhere, in every cell. (Without the
    # learning curve, `--fractions` with no value: its extra DOS fits doubled this step's time
    # and assert nothing the @test columns do not. On the trained set: at these sizes the gate
    # refuses most learned files.)
    ceiling_out = tmp_path / "ceiling"
    dirs = [str(out / "data" / e) for e in ("two_passages", "forest", "maze", "bugtrap", "rooms")]
    r = subprocess.run([sys.executable, "-m", "metareason_ros.offline.studies.ceiling", "--data",
                        *dirs, "--models", str(out / "candidates"), "--planner", "RRTstar",
                        "--fractions",
                        "--out", str(ceiling_out)], capture_output=True, text=True,
                       env=env, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    study = json.load(open(str(ceiling_out) + ".json"))
    cells = study["results"]["RRTstar"]["cells"]
    assert set(cells) == {"0.8", "0.6", "0.4", "0.2"}
    for w, rows in cells.items():
        for col in ("dos@test", "dos@test/gt", "model_based@test"):
            assert rows[col]["mean"] <= rows["oracle"]["mean"] + 1e-9, (w, col)
        for fixed in ("fixed_time", "best_fixed_time"):
            assert rows["best_fixed_time@test"]["mean"] >= rows[fixed]["mean"] - 1e-9, (w, fixed)
    assert "| **mean G** |" in (tmp_path / "ceiling.md").read_text()
