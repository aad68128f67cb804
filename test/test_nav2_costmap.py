"""planner_node on Nav2's global costmap while it updates, on real processes over DDS: a
Nav2-inflated costmap (lethal obstacles, the inscribed band, decaying inflation) of a 1.5 M-cell
building, republished at 1 Hz on ``global_costmap/costmap`` (reliable, transient local) with an
obstacle that moves on every message, while goals are sent one after another.

Every goal is planned (the inflation band is not an obstacle with ``map_kind: costmap``), the
changed maps are taken in while the goals run, and no request waits for a build once the first
map is built.
The same scenario is `metareason bench costmap`.
"""
import pytest

from metareason_ros.offline.bench.costmap_bench import scenario
from metareason_ros.nodes import interfaces
from metareason_ros.testing import harness
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(interfaces.compute_path_to_pose()[0] is None,
                       reason="no ComputePathToPose type (metareason_msgs not built)"),
]


def test_goals_while_a_large_costmap_updates_at_1_hz(tmp_path):
    res = scenario(cells=1_500_000, episodes=4, running_time=0.5, steps=25, rate=1.0,
                   planner="RRTstar", domain=harness.pick_domain_id(97, 101), tmp=str(tmp_path),
                   min_seconds=15.0)
    assert res["cells"] >= 1_500_000
    assert res["error_codes"] and all(c == 0 for c in res["error_codes"]), res
    assert res["maps_built_during_goals"] >= 1, res  # the moving obstacle was taken in
    assert res["requests_that_waited_for_a_map"] == 0, res
    # what a request spends besides planning (goal and result round trips, pose checks)
    assert res["overhead_s_max"] < 2.0, res
    assert res["node_exit_codes"] == [0, 0], res
