"""End to end over DDS (the node stacks: _node_stack.py; their fixtures: conftest.py).

make_plan and goal_pose on the shared stack: the demo path (a plan, its profile, the
meta-reasoner's stop), RViz's goal_pose from the initial pose, one plan at a time (BUSY).
"""
import math
import time

import pytest

from _node_stack import (RUNNING_TIME, STEPS, FIXED_TIME, W, LONG_EPISODES, CALL_TIMEOUT, WAIT,
                         _plan, _end, _arrival, _request_event, _episodes_since, _failure, _line)
from metareason_ros.nodes import conversions as conv


def test_plan_profile_and_metareasoner_stop(stack, bundled):
    ws, start, goal = bundled
    path, seconds, t0 = _plan(stack, start, goal)
    assert path.poses, "no path"
    assert path.header.frame_id == "map"
    poses = conv.path_from_msg(path)
    assert poses[0] == pytest.approx(start, abs=1e-6)
    assert math.hypot(poses[-1][0] - goal[0], poses[-1][1] - goal[1]) <= 1.0
    end = _end(stack, t0)
    eid = end["episode_id"]
    events = stack.mon.episode_events(eid)
    assert set(events) == {"request", "start", "end"}
    assert events["start"]["start"] == pytest.approx(start) and events["start"]["goal"] == \
        pytest.approx(goal)
    # profile: steps 0..k, each once, for T = STEPS, costs never rising, times in step order
    samples = stack.mon.wait_for(lambda: (lambda s: s if len(s) == end["stop_step"] + 1
                                          else None)(stack.mon.samples(eid)), WAIT)
    assert samples, (end, len(stack.mon.samples(eid)))
    steps = [s.step for s in samples]
    assert steps == list(range(end["stop_step"] + 1))
    assert all(s.steps == STEPS and s.running_time_s == RUNNING_TIME for s in samples)
    assert samples[0].cost == pytest.approx(end["first_cost"]) and samples[0].time_s == 0.0
    costs = [s.cost for s in samples]
    assert all(b <= a + 1e-9 for a, b in zip(costs, costs[1:]))
    times = [s.time_s for s in samples]
    dt = RUNNING_TIME / STEPS
    assert all(t >= i * dt - 1e-9 for i, t in enumerate(times)) and times == sorted(times)
    # the meta-reasoner answered the steps and stopped at its step, before the running time
    decisions = stack.mon.wait_for(lambda: stack.mon.decisions_for(eid), WAIT)
    first_stop = next(d for d in decisions if d.stop)
    assert first_stop.step == FIXED_TIME[W]
    assert all(not d.stop for d in decisions if d.step < first_stop.step)
    assert end["stop_reason"] == "metareasoner" and end["decision_step"] == first_stop.step
    assert first_stop.step <= end["stop_step"] < STEPS
    # the policy came from the model file, found by "auto"
    config = [s for _, s in stack.mon.statuses("metareasoner_node: config")]
    assert config and config[-1].message.startswith("policy fixed_time")
    # the normaliser used the map (grid geodesic > straight line) and q is in [0, 1]
    assert first_stop.predicted_optimum > _line(goal, start)
    assert all(0.0 <= d.q <= 1.0 for d in decisions)


def test_rviz_goal_pose_plans_from_the_initial_pose_onto_plan(stack, bundled):
    """metareason/goal_pose (RViz's "2D Goal Pose" remapped) plans from the last initialpose
    and publishes the plan on metareason/plan; a goal before any start is refused, unpublished."""
    from geometry_msgs.msg import PoseWithCovarianceStamped

    ws, start, goal = bundled
    mon = stack.mon
    assert mon.wait_for(lambda: mon.goal_pub.get_subscription_count() >= 1
                        and mon.initial_pose_pub.get_subscription_count() >= 1, WAIT)
    initial = PoseWithCovarianceStamped()
    initial.header.frame_id = "map"
    initial.pose.pose = conv.xyyaw_to_pose(*start)
    mon.initial_pose_pub.publish(initial)  # "2D Pose Estimate", then "2D Goal Pose"
    # initialpose and goal_pose are two topics: DDS orders neither against the other, so while
    # the planner answers that it has no start yet, the goal is sent again
    plan, t_goal = None, None
    for _ in range(50):
        t_goal = time.monotonic()
        mon.goal_pub.publish(conv.pose_stamped(*goal, frame_id="map"))
        def failed():
            return [st for _, st in mon.statuses("planner_node: goal_pose", t_goal)
                    if st.message.startswith("START_INVALID")]
        got = mon.wait_for(lambda: [p for t, p in mon.plans if t >= t_goal] or failed(),
                           CALL_TIMEOUT)
        assert got, "neither a plan nor a failure for the goal"
        plans = [p for t, p in mon.plans if t >= t_goal]
        if plans:
            plan = plans[-1]
            break
        assert "no start for goal_pose" in failed()[0].message  # the only way it may fail
        time.sleep(0.1)
    assert plan is not None, "the initial pose never reached the planner"
    poses = conv.path_from_msg(plan)
    assert poses[0] == pytest.approx(start, abs=1e-6) and plan.header.frame_id == "map"
    end = _end(stack, t_goal)
    assert end["source"] == "goal_pose" and end["stop_reason"] == "metareasoner"
    assert end["start"] == pytest.approx(start)


def test_two_concurrent_requests_one_is_busy(stack, bundled):
    ws, start, goal = bundled
    # a long first episode (the stop at step 10 of its running time's work): the second request
    # is sent while it runs, and is answered BUSY at once, not queued behind it. A first
    # episode that ended before the second request arrived (the second then plans) proves
    # nothing and runs again with a longer running time (LONG_EPISODES)
    for running_time in LONG_EPISODES:
        assert stack.set_parameters("planner_node", {"running_time": running_time}) == \
            [(True, "")]
        t0 = time.monotonic()
        first = stack.mon.call_async(stack.mon.request(start, goal))
        eid = _request_event(stack, t0)
        second = stack.mon.call_async(stack.mon.request(start, goal))
        assert stack.mon.wait_for(second.done, CALL_TIMEOUT)
        t_busy = time.monotonic()
        if not second.result().plan.poses:  # answered while the first one held the planner
            break
        assert stack.mon.wait_for(first.done, CALL_TIMEOUT) and stack.idle()
    else:
        pytest.fail(f"every first episode ({LONG_EPISODES} s) ended before the second request")
    st = _failure(stack, t0, "BUSY")
    assert "one plan at a time" in st.message and st.level == st.WARN
    assert stack.mon.wait_for(first.done, CALL_TIMEOUT)
    assert first.result().plan.poses
    assert _arrival(stack, eid, "end") > t_busy  # answered while the first one ran
    assert _episodes_since(stack, t0) == {eid}  # the busy one was never planned
    path, _, _ = _plan(stack, start, goal)  # and the node is free again
    assert path.poses
