"""The nodes under a lifecycle manager, on real processes over DDS: a transition the current
state does not offer (``configure`` to an active node: nav2_lifecycle_manager's first request)
is refused with ``success: false`` and the node stays in its state and keeps serving; with
``autostart: false`` a manager's bring-up (configure all, then activate all) works.

The requests go through lifecycle_msgs' change_state / get_state services, as a manager's do.
"""
import time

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
    s = Nav2Stack(str(tmp_path), domains=(97, 101))  # autostart: both active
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
    s = Nav2Stack(str(tmp_path), autostart=False, domains=(97, 101))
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
        _bond_as_a_manager_sees_it(s)
    finally:
        codes = s.close()
    assert codes == [0, 0], s.logs()


def _bond_as_a_manager_sees_it(stack) -> None:
    """Heartbeats from each active node on ``bond`` (id: the node's name), as
    nav2_lifecycle_manager expects; the manager's end answered, the bond forms; deactivate
    breaks it (active = false)."""
    try:
        from bond.msg import Status
    except ImportError:
        return  # no bond type here: the nodes send none (docs/ros.md)
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    mon = stack.mon
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    heard = []
    with mon._spin_lock:
        mon.node.create_subscription(Status, "bond", lambda m: heard.append(
            (time.monotonic(), m)), qos)
        pub = mon.node.create_publisher(Status, "bond", qos)

    def from_node(name, since=0.0, active=True):
        return [m for t, m in list(heard) if t >= since and m.id == name
                and m.active == active and m.instance_id != "manager"]

    for node in NODES:
        assert mon.wait_for(lambda: len(from_node(node)) >= 5, 30.0), node
    t0 = time.monotonic()
    while time.monotonic() < t0 + 30.0:  # the manager's end of the planner's bond
        pub.publish(Status(id="planner_node", instance_id="manager", active=True,
                           heartbeat_timeout=4.0, heartbeat_period=0.1))
        time.sleep(0.1)
        states = mon.statuses("planner_node: state", t0)
        if states and dict((kv.key, kv.value) for kv in states[-1][1].values)["bond"] == "formed":
            break
    else:
        raise AssertionError("the planner never saw the manager's heartbeats")
    t1 = time.monotonic()
    assert mon.lifecycle("planner_node", "deactivate") is True
    assert mon.wait_for(lambda: from_node("planner_node", t1, active=False), 10.0)
    assert mon.lifecycle("planner_node", "activate") is True
