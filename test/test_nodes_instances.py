"""planner_node with ``instances: 2`` on real processes over DDS: two planning worker processes
on one request, one profile, one stop decision from metareasoner_node for both, the better path.

The stack is test_nav2's (a 12 x 8 m map at 0.05 m, a 0.5 x 0.4 m robot, the built-in
``fraction`` policy stopping at 0.3 of the running time); k instances run on the steady clock.
"""
import re
import time

import pytest

from metareason_ros.nodes import conversions as conv
from metareason_ros.nodes import interfaces

from _procs import children
from test_nav2 import GOAL, START, STARTUP, Nav2Stack, _result

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(interfaces.compute_path_to_pose()[0] is None,
                       reason="no ComputePathToPose type (metareason_msgs not built)"),
]
K2 = {"instances": 2, "clock": "wall", "running_time": 2.0, "steps": 40, "seed": 5}


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat", encoding="utf-8") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / 100.0  # utime + stime, clock ticks


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    s = Nav2Stack(str(tmp_path_factory.mktemp("instances")), planner_params=K2,
                  domains=(85, 88))
    try:
        assert s.mon.action_client().wait_for_server(timeout_sec=STARTUP), s.logs()
        s.publish_map_until_ready()
        yield s
    finally:
        codes = s.close()
        assert codes == [0, 0], s.logs()


def test_two_instances_stop_on_one_decision_and_return_the_better_path(stack):
    from action_msgs.msg import GoalStatus

    workers = children(stack.planner.pid)
    assert len(workers) == 2, f"expected two planning workers, found {workers}"
    t0 = time.monotonic()
    result, status = _result(stack, START, GOAL, planner_id="GridBased")
    assert status == GoalStatus.STATUS_SUCCEEDED, (result.error_code, result.error_msg,
                                                  stack.logs())
    poses = conv.path_from_msg(result.path)
    assert len(poses) > 10
    end = stack.mon.wait_for(lambda: stack.mon.last_episode_end(t0), 10.0)
    assert end is not None and end.get("instances") in (2, "2"), end
    assert end["stop_reason"] == "metareasoner", end
    assert end["stop_step"] < K2["steps"], end  # stopped early: at the fraction policy's step
    # the planner logs each instance's final cost: the path returned is the better one
    log = stack.logs()
    costs = [float(c) for c in re.findall(r"instance \d: cost ([0-9.]+)", log)]
    assert len(costs) >= 2, log
    assert float(end["final_cost"]) == pytest.approx(min(costs[-2:]), abs=1e-3)
    # one decision stopped both: neither worker keeps planning after the answer
    before = [_cpu_seconds(p) for p in workers]
    time.sleep(1.5)
    after = [_cpu_seconds(p) for p in workers]
    assert all(b - a < 0.3 for a, b in zip(before, after)), (before, after)


def test_the_published_profile_is_one_profile_of_the_steps(stack):
    t0 = time.monotonic()
    result, status = _result(stack, START, GOAL, planner_id="GridBased")
    end = stack.mon.wait_for(lambda: stack.mon.last_episode_end(t0), 10.0)
    samples = stack.mon.samples(end["episode_id"])
    steps = [s.step for s in samples]
    assert steps == sorted(set(steps)) and steps[0] == 0  # one sample per step, in order
    costs = [s.cost for s in samples]
    assert all(b <= a + 1e-9 for a, b in zip(costs, costs[1:]))  # the best of any instance
