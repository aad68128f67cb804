"""End to end over DDS (the node stacks: _node_stack.py; their fixtures: conftest.py).

`metareason demo`: both nodes as processes, one plan, a summary and a picture.
"""
import math
import os

import pytest

from _node_stack import STEPS, FIXED_TIME_2S, W, STARTUP, ROOT, new_domain, write_models
from metareason_ros.testing import harness


def test_metareason_demo_command(tmp_path):
    """`metareason demo`: both nodes as processes on a domain of its own, one plan, a summary
    and a picture; the nodes end with exit code 0. Its 2 s episode is decided by the model
    set for 2 s, and the summary says so."""
    import json
    import subprocess
    import sys

    models = write_models(str(tmp_path / "models"))
    write_models(models, FIXED_TIME_2S, os.path.join("budgets", "2s"))
    png = tmp_path / "demo.png"
    domain = new_domain()
    proc = subprocess.run(
        [sys.executable, "-m", "metareason_ros.cli.main", "demo", "--running-time", "2.0",
         "--steps", str(STEPS), "--w", str(W), "--model-dir", models,
         "--json", "--out", str(png), "--domain-id", str(domain), "--log-dir",
         str(tmp_path / "logs"), "--timeout", str(STARTUP)],
        capture_output=True, text=True, timeout=600, cwd=ROOT, env=harness.ros_env(domain))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["status"] == "solved" and out["node_exit_codes"] == [0, 0]
    assert out["policy"] == "fixed_time" and out["stop_reason"] == "metareasoner"
    assert out["decision_step"] == FIXED_TIME_2S[W] <= out["stop_step"] < STEPS
    assert "the 2 s models" in out["policy_note"], out["policy_note"]
    assert out["profile_steps"] == list(range(out["stop_step"] + 1))
    assert out["path_length_m"] > math.hypot(out["goal"][0] - out["start"][0],
                                             out["goal"][1] - out["start"][1])
    assert out["final_cost"] <= out["first_cost"]
    assert out["predicted_optimum"] > 0 and 0.0 <= out["q"] <= 1.0 and 0.0 < out["t"] < 1.0
    assert out["utility"] == pytest.approx(W * out["q"] - (1 - W) * out["t"])
    assert png.stat().st_size > 10_000
