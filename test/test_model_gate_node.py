"""The real metareasoner_node, asked by name for a policy whose manifest records a held-out cell
below fixed time at its w: it runs it, says so once in its log and on its config diagnostics
(WARN), naming the better shipped method."""
import os
import signal

from metareason_ros.offline.evaluation.shipping import gate_in_place
from metareason_ros.core.policies.simple import FixedTimePolicy
from metareason_ros.offline.training.synthetic_profiles import synthetic_profiles
from metareason_ros.testing import harness
from test_model_gate import PLANNER, WS, _evaluation, _write, stops_at_once

STARTUP = 60.0


def test_the_node_warns_once_naming_the_better_shipped_method(tmp_path):
    train, test = synthetic_profiles(n_workspaces=60, runs=4, steps=50, seed=3) \
        .split_by_workspace(0.4, seed=0)
    d = str(tmp_path / "models")
    _write(d, FixedTimePolicy.fit(train, WS), "fixed_time")
    _write(d, stops_at_once(), "best_fixed_time")
    gate_in_place(d, _evaluation(d, test, str(tmp_path / "e.json")), remove=False,
                  log=lambda _: None)
    domain = harness.pick_domain_id(60, 99)
    mon = harness.Monitor(domain, "gate_monitor")
    proc = harness.start_node("metareasoner_node", domain,
                              {"policy": "best_fixed_time", "w": 0.6, "planner": PLANNER,
                               "model_dir": d, "normaliser": "geodesic"},
                              log_path=str(tmp_path / "mr.log"))
    try:
        def config():
            for _, s in mon.statuses("metareasoner_node: config"):
                values = {kv.key: kv.value for kv in s.values}
                if values.get("policy") == "best_fixed_time":
                    return s, values
            return None

        found = mon.wait_for(config, STARTUP)
        assert found, harness.read_log(proc)[-3000:]
        status, values = found
        warning = values["policy_warning"]
        assert "policy 'best_fixed_time' for RRTstar" in warning
        assert "below fixed time at w 0.6" in warning
        assert "the better shipped method there is 'fixed_time'" in warning
        assert status.level == status.WARN
    finally:
        code = harness.stop_node(proc, signal.SIGINT)
        mon.close()
    log = harness.read_log(proc)
    assert code == 0, log[-3000:]
    assert log.count(warning) == 1, log[-3000:]  # said once, at start-up
    assert "Traceback" not in log
    assert os.path.exists(os.path.join(d, "policies", PLANNER, "best_fixed_time.npz"))
