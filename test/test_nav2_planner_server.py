"""planner_server mode: planner_node run as Nav2's planner_server, serving Nav2's names with
nav2_msgs' types, as bt_navigator's stock trees and nav2_simple_commander call them.

Real processes over DDS; the node is started named planner_server (``-r __node:=...``) with
``planner_server_mode: true``; the client side uses nav2_msgs directly (the real package where
Nav2 is installed, else the stand-in scripts/build_msgs.py builds from Jazzy's definitions).
"""
import os

import pytest

from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import interfaces
from metareason_ros.testing import harness

from test_nav2 import GOAL, START, STARTUP, WAIT, Nav2Stack

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(interfaces.compute_path_to_pose(nav2_only=True)[0] is None,
                       reason="nav2_msgs does not import (scripts/build_msgs.py builds it)"),
]


class PlannerServerStack(Nav2Stack):
    def start(self, kind, params):
        if kind == "planner_node":
            params = {**params, "planner_server_mode": True}
            remaps = {"__node": "planner_server"}
        else:
            remaps = None
        return harness.start_node(kind, self.domain, params, params_file=None,
                                  log_path=os.path.join(self.tmp, f"{kind}.log"),
                                  remaps=remaps)


def test_nav2_names_and_types_and_a_plan_through_them(tmp_path):
    from nav2_msgs.action import ComputePathToPose
    from nav2_msgs.srv import IsPathValid
    from rclpy.action import ActionClient, get_action_names_and_types

    s = PlannerServerStack(str(tmp_path), domains=(91, 96))
    try:
        node = s.mon.node
        client = ActionClient(node, ComputePathToPose, "compute_path_to_pose")
        assert client.wait_for_server(timeout_sec=STARTUP), s.logs()
        assert s.mon.lifecycle("planner_server") == "active", s.logs()
        s.publish_map_until_ready("planner_server")
        actions = dict(get_action_names_and_types(node))
        assert actions.get("/compute_path_to_pose") == ["nav2_msgs/action/ComputePathToPose"]
        assert actions.get("/compute_path_through_poses") == \
            ["nav2_msgs/action/ComputePathThroughPoses"]
        assert "/metareason/compute_path_to_pose" not in actions  # one set of names
        services = dict(node.get_service_names_and_types())
        assert services.get("/is_path_valid") == ["nav2_msgs/srv/IsPathValid"]

        goal = ComputePathToPose.Goal()
        goal.goal = conv.pose_stamped(*GOAL)
        goal.start = conv.pose_stamped(*START)
        goal.use_start = True
        goal.planner_id = "GridBased"
        result = s.mon._action_call(client.send_goal_async, goal)
        handle = s.mon._wait(result, WAIT)
        assert handle is not None and handle.accepted, s.logs()
        res = s.mon._wait(handle.get_result_async(), WAIT)
        assert res is not None and res.result.error_code == 0, (res, s.logs())
        poses = conv.path_from_msg(res.result.path)
        assert len(poses) > 10

        valid = node.create_client(IsPathValid, "is_path_valid")
        assert valid.wait_for_service(timeout_sec=30.0)
        req = IsPathValid.Request()
        req.path = res.result.path
        out = s.mon._wait(valid.call_async(req), 30.0)
        assert out is not None and out.is_valid, s.logs()
        # the meta-reasoner decided the episode, as under the project's own names
        assert s.mon.wait_for(lambda: s.mon.last_episode_end() is not None, 30.0)
        assert s.mon.last_episode_end()["decisions"] > 0
    finally:
        codes = s.close()
    assert codes == [0, 0], s.logs()
