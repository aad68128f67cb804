"""A stock Nav2 bring-up of the nodes, as navigation_launch.py makes it, on real processes.

The params file holds the planner_server section of Jazzy's stock nav2_params.yaml verbatim
(a Nav2 plugin class in GridBased.plugin, Nav2 keys the node does not use) under planner_node,
and every section's ``autostart`` key rewritten to true, as nav2_bringup's RewrittenYaml does.
A lifecycle manager stand-in that behaves as nav2_lifecycle_manager (configure all, activate
all, abort at the first failed transition, wait for each node's bond) brings both nodes up;
every transition succeeds and the planner plans. The nodes are not started with
``autostart_node``: Nav2's default (wait for the manager) applies.
"""
import os
import signal
import time

import pytest
import yaml

from metareason_ros.nodes import interfaces
from metareason_ros.testing import harness

from test_nav2 import (GOAL, NODE_PARAMS, PLANNER, START, STARTUP, Nav2Stack, _result,
                       new_domain)

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(interfaces.compute_path_to_pose()[0] is None,
                       reason="no ComputePathToPose type (metareason_msgs not built)"),
]

# The planner_server section of nav2_bringup's params/nav2_params.yaml (Jazzy), verbatim.
STOCK_PLANNER_SERVER = """
planner_server:
  ros__parameters:
    expected_planner_frequency: 20.0
    planner_plugins: ["GridBased"]
    costmap_update_timeout: 1.0
    GridBased:
      plugin: "nav2_navfn_planner::NavfnPlanner"
      tolerance: 0.5
      use_astar: false
      allow_unknown: true
"""
NAV2_UNUSED = ("GridBased.allow_unknown", "GridBased.tolerance", "GridBased.use_astar",
               "autostart", "costmap_update_timeout", "expected_planner_frequency")


def _params_file(tmp) -> str:
    """Stock planner_server keys plus this test's map and robot, each section's autostart
    rewritten to true (RewrittenYaml)."""
    stock = yaml.safe_load(STOCK_PLANNER_SERVER)["planner_server"]["ros__parameters"]
    planner = {**stock, **PLANNER, "autostart": True}
    mr = {**NODE_PARAMS, "policy": "fraction", "normaliser": "geodesic", "autostart": True}
    doc = {"planner_node": {"ros__parameters": planner},
           "metareasoner_node": {"ros__parameters": mr}}
    path = os.path.join(tmp, "nav2_params.yaml")
    with open(path, "w", encoding="utf-8") as f:
        yaml.safe_dump(doc, f)
    return path


class BringupStack(Nav2Stack):
    """Nav2Stack's map, monitor and helpers, the nodes started from the rewritten params file
    and left to the manager (no autostart_node)."""

    def __init__(self, tmp):
        self.params_file = _params_file(tmp)
        super().__init__(tmp, domains=(97, 101))

    def start(self, kind, params):
        return harness.start_node(kind, self.domain, None, params_file=self.params_file,
                                  log_path=os.path.join(self.tmp, f"{kind}.log"),
                                  autostart_node=None)


def test_a_navigation_launch_bringup_reaches_active_and_plans(tmp_path):
    try:
        import bond.msg  # noqa: F401
    except ImportError:
        pytest.skip("bond/msg/Status is not built (scripts/build_msgs.py)")
    s = BringupStack(str(tmp_path))
    try:
        mon = s.mon
        for node in ("planner_node", "metareasoner_node"):
            assert mon.lifecycle(node, timeout=STARTUP) == "unconfigured", s.logs()
        manager = harness.LifecycleManagerStandIn(mon, ["planner_node", "metareasoner_node"],
                                                  bond_timeout=4.0)
        ok, why = manager.bring_up()
        assert ok, (why, manager.log, s.logs())
        assert [r for _, _, r in manager.log] == [True] * 4
        for node in ("planner_node", "metareasoner_node"):
            assert mon.lifecycle(node) == "active"
        s.publish_map_until_ready()
        result, _ = _result(s, START, GOAL, planner_id="GridBased")
        assert result.error_code == 0, result.error_msg
        log = harness.read_log(s.planner)
        # one warning names the plugin class and what runs instead ...
        assert log.count("'nav2_navfn_planner::NavfnPlanner' is a Nav2 planner plugin") == 1, log
        # ... and one names every Nav2 key without effect here
        unused = [line for line in log.splitlines() if "have no effect on this node" in line]
        assert len(unused) == 1, log
        for key in NAV2_UNUSED:
            assert key in unused[0], (key, unused[0])
    finally:
        codes = s.close()
    assert codes == [0, 0], s.logs()


def test_nav2_keys_never_stop_the_node_and_bond_period_zero_turns_the_bond_off(tmp_path):
    """The stock keys with a standalone start (autostart_node true) and Nav2's switch for
    the bond: the node comes up active and sends no heartbeat."""
    path = _params_file(str(tmp_path))
    domain = new_domain(97, 101)
    log_path = os.path.join(str(tmp_path), "planner.log")
    proc = harness.start_node("planner_node", domain, {"bond_heartbeat_period": 0.0},
                              params_file=path, log_path=log_path)
    mon = harness.Monitor(domain, "bond_watch")
    try:
        manager = harness.LifecycleManagerStandIn(mon, [], bond_timeout=4.0)
        assert mon.lifecycle("planner_node", timeout=STARTUP) == "active", \
            harness.read_log(proc)
        time.sleep(1.5)  # 15 heartbeat periods
        assert "planner_node" not in manager.heard
        assert "no bond heartbeats: bond_heartbeat_period is 0" in harness.read_log(proc)
        assert proc.poll() is None
    finally:
        code = harness.stop_node(proc, signal.SIGINT)
        mon.close()
    assert code == 0, harness.read_log(proc)
