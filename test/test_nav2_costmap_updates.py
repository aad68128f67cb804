"""Plans follow Nav2's costmap patches: one full costmap, then only map_msgs/OccupancyGridUpdate.

As Nav2's costmap publisher with ``always_send_full_costmap: false`` (its code default): the full
costmap once on ``map`` (transient local), then patches on ``map_updates`` (remapped from
``global_costmap/costmap_updates`` in a real stack). A patch that closes the serpentine map's
only passage makes the next plan fail; one that reopens it makes it succeed again; a patch that
does not fit the map is refused with a log line and the map kept. Real processes over DDS.
"""
import os
import signal
import time

import numpy as np
import pytest

from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import interfaces
from metareason_ros.nodes import protocol as proto
from metareason_ros.testing import harness

from test_nav2 import GOAL, NODE_PARAMS, PLANNER, RES, START, STARTUP, WAIT, nav2_map, new_domain

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(interfaces.compute_path_to_pose()[0] is None,
                       reason="no ComputePathToPose type (metareason_msgs not built)"),
]
# wall A (x 3.9-4.1 m) is open only at the top (y 6.5-8 m): this patch closes it
PASSAGE = dict(x=int(round(3.9 / RES)), y=int(round(6.5 / RES)), width=int(round(0.2 / RES)),
               height=int(round(1.5 / RES)))


def _update(cls, value, frame="map", **box):
    msg = cls()
    msg.header.frame_id = frame
    for k, v in box.items():
        setattr(msg, k, v)
    msg.data = [int(value)] * (box["width"] * box["height"])
    return msg


@pytest.fixture
def update_type():
    cls = interfaces.occupancy_grid_update()
    if cls is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("map_msgs/OccupancyGridUpdate does not import (scripts/build_msgs.py)")
        pytest.skip("map_msgs/OccupancyGridUpdate is not built (scripts/build_msgs.py)")
    return cls


def test_plans_follow_the_patches_of_a_costmap(tmp_path, update_type):
    domain = new_domain(91, 96)
    params = {**PLANNER, "map_kind": "costmap"}
    planner = harness.start_node("planner_node", domain, params,
                                 log_path=os.path.join(str(tmp_path), "planner.log"))
    mr = harness.start_node("metareasoner_node", domain,
                            {**NODE_PARAMS, "map_kind": "costmap", "policy": "fraction",
                             "normaliser": "geodesic"},
                            log_path=os.path.join(str(tmp_path), "mr.log"))
    mon = harness.Monitor(domain, "costmap_client")
    # a costmap publisher: the full map once, transient local; patches the same QoS
    full = mon.node.create_publisher(type(conv.workspace_to_occupancy_grid(nav2_map())),
                                     proto.TOPIC_MAP, proto.MAP_QOS)
    patches = mon.node.create_publisher(update_type, proto.TOPIC_MAP_UPDATES, proto.MAP_QOS)

    def logs():
        return "\n".join(f"--- {n}\n{harness.read_log(p)[-3000:]}"
                         for n, p in (("planner", planner), ("mr", mr)))

    def patch_and_wait(msg):
        t0 = time.monotonic()
        msg.header.stamp = mon.node.get_clock().now().to_msg()
        patches.publish(msg)
        assert mon.wait_for(lambda: any(st.message.startswith("ready:") for _, st in
                                        mon.statuses("planner_node: map", t0)), WAIT), logs()

    try:
        assert mon.action_client().wait_for_server(timeout_sec=STARTUP), logs()
        t0 = time.monotonic()
        msg = conv.workspace_to_occupancy_grid(nav2_map())
        msg.header.stamp = mon.node.get_clock().now().to_msg()
        full.publish(msg)
        assert mon.wait_for(lambda: any(st.message.startswith("ready:") for _, st in
                                        mon.statuses("planner_node: map", t0)), STARTUP), logs()
        result, _ = mon.compute_path(START, GOAL, timeout=WAIT)
        assert result is not None and result.error_code == 0, (result, logs())

        patch_and_wait(_update(update_type, 100, **PASSAGE))  # the passage closed
        result, _ = mon.compute_path(START, GOAL, timeout=WAIT)
        assert result is not None and result.error_code in (207, 208), (result, logs())

        # a patch off the map: refused, the closed map kept
        bad = _update(update_type, 0, x=msg.info.width - 2, y=0, width=10, height=1)
        bad.header.stamp = mon.node.get_clock().now().to_msg()
        patches.publish(bad)
        assert mon.wait_for(lambda: "does not fit the 240 x 160 map" in
                            harness.read_log(planner), 30.0), logs()
        result, _ = mon.compute_path(START, GOAL, timeout=WAIT)
        assert result is not None and result.error_code in (207, 208), (result, logs())

        patch_and_wait(_update(update_type, 0, **PASSAGE))  # reopened
        result, _ = mon.compute_path(START, GOAL, timeout=WAIT)
        assert result is not None and result.error_code == 0, (result, logs())
        poses = conv.path_from_msg(result.path)
        assert np.any(poses[:, 1] > 6.5)  # through the reopened passage
        assert full.get_subscription_count() >= 1  # one full map, never republished
    finally:
        codes = [harness.stop_node(p, signal.SIGINT) for p in (planner, mr)]
        mon.close()
    assert codes == [0, 0], logs()
