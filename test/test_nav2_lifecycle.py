"""The nodes under a lifecycle manager, on real processes over DDS: a transition the current
state does not offer (``configure`` to an active node: nav2_lifecycle_manager's first request)
is refused with ``success: false`` and the node stays in its state and keeps serving; with
``autostart: false`` a manager's bring-up (configure all, then activate all) works.

The requests go through lifecycle_msgs' change_state / get_state services, as a manager's do.
"""
import pytest

from metareason_ros.nodes import interfaces

from test_nav2 import GOAL, START, STARTUP, Nav2Stack, _result

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(interfaces.compute_path_to_pose()[0] is None,
                       reason="no ComputePathToPose type (metareason_msgs not built)"),
]
NODES = ("planner_node", "metareasoner_node")


def _served(stack) -> None:
    """A plan answered, with the meta-reasoner's decisions on its steps."""
    result, _ = _result(stack, START, GOAL)
    assert result.error_code == 0, result.error_msg
    mon = stack.mon
    assert mon.wait_for(lambda: mon.last_episode_end() is not None, 30.0)
    end = mon.last_episode_end()
    assert end["decisions"] > 0, end  # the meta-reasoner answered this episode's steps


def test_invalid_transitions_are_refused_and_the_nodes_keep_serving(tmp_path):
    s = Nav2Stack(str(tmp_path))  # autostart: both active
    try:
        mon = s.mon
        assert mon.action_client().wait_for_server(timeout_sec=STARTUP), s.logs()
        s.publish_map_until_ready()
        for node in NODES:
            assert mon.lifecycle(node) == "active", s.logs()
            # what nav2_lifecycle_manager sends first, then another the state does not offer
            for transition in ("configure", "activate", "cleanup"):
                assert mon.lifecycle(node, transition) is False, (node, transition, s.logs())
                assert mon.lifecycle(node) == "active", (node, transition)
            assert s.planner.poll() is None and s.mr.poll() is None, s.logs()
        _served(s)
        for node in NODES:
            log = s.logs()
            assert "lifecycle request refused: transition configure is not available in " \
                "state 'active'" in log, log
        # a valid transition still runs after the refusals
        assert mon.lifecycle("planner_node", "deactivate") is True
        assert mon.lifecycle("planner_node", "deactivate") is False  # not twice
        assert mon.lifecycle("planner_node") == "inactive"
        assert mon.lifecycle("planner_node", "activate") is True
        _served(s)
    finally:
        codes = s.close()
    assert codes == [0, 0], s.logs()


def test_a_managers_bring_up_with_autostart_false(tmp_path):
    s = Nav2Stack(str(tmp_path), autostart=False)
    try:
        mon = s.mon
        for node in NODES:  # nav2_lifecycle_manager: configure every node, then activate each
            assert mon.lifecycle(node) == "unconfigured", s.logs()
            assert mon.lifecycle(node, "activate") is False  # not offered before configure
            assert mon.lifecycle(node) == "unconfigured"
        for node in NODES:
            assert mon.lifecycle(node, "configure") is True, s.logs()
        for node in NODES:
            assert mon.lifecycle(node, "activate") is True, s.logs()
            assert mon.lifecycle(node) == "active"
        assert mon.action_client().wait_for_server(timeout_sec=STARTUP), s.logs()
        s.publish_map_until_ready()
        _served(s)
        # a manager restarted on a live stack sends configure again: refused, still serving
        assert mon.lifecycle("planner_node", "configure") is False
        _served(s)
    finally:
        codes = s.close()
    assert codes == [0, 0], s.logs()
