"""End to end over DDS (the node stacks: _node_stack.py; their fixtures: conftest.py).

Faults: the planning worker killed mid-plan (PLANNER_CRASHED, then a fresh worker), the
meta-reasoner killed mid-episode, absent, started late, fed stale or malformed messages.
"""
import math
import os
import signal
import time

import pytest

from _node_stack import (STEPS, FIXED_TIME, W, SHORT, LONG_EPISODES, CALL_TIMEOUT, WAIT, STARTUP,
                         _plan, _end, _arrival, _request_event, _failure, _line)
from _procs import children
from metareason_ros.nodes import protocol as proto


def test_a_crashed_planning_worker_fails_one_request_and_is_replaced(make_stack, sample):
    ws, start, goal = sample
    stack = make_stack(planner_params={"running_time": 3.0})  # killed well inside phase 2
    workers = children(stack.planner.pid)
    assert len(workers) == 1, workers  # planning runs in a process of its own
    t0 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    eid = _request_event(stack, t0)
    assert stack.mon.wait_for(lambda: len(stack.mon.samples(eid)) >= 2, WAIT)
    os.kill(workers[0], signal.SIGKILL)  # as if OMPL had crashed mid-plan
    assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
    assert not fut.result().plan.poses
    st = _failure(stack, t0, "PLANNER_CRASHED")
    assert "exit code -9" in st.message and st.level == st.ERROR
    end = _end(stack, t0, eid)
    assert end["status"] == "failed" and end["stop_reason"] == "PLANNER_CRASHED"
    # the node lives on: the next request starts a new worker, rebuilds the map, plans
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    assert _end(stack, t1)["status"] == "solved"
    assert stack.planner.poll() is None
    new = children(stack.planner.pid)
    assert len(new) == 1 and new != workers
    assert "map rebuilt in the new planning worker" in stack.log(stack.planner)


def test_metareasoner_killed_mid_episode(make_stack, sample):
    """The planner does not wait for a meta-reasoner that died: it plans to its running time,
    answers, and says the meta-reasoner answered only some steps."""
    ws, start, goal = sample
    # "none" never stops: the episode can only end by its running time, killed or not. An
    # episode that ended before the kill was done proves nothing: again, on a stack of its own,
    # with a longer running time (LONG_EPISODES)
    for running_time in LONG_EPISODES:
        stack = make_stack(planner_params={"running_time": running_time},
                           mr_params={"policy": "none"})
        t0 = time.monotonic()
        fut = stack.mon.call_async(stack.mon.request(start, goal))
        eid = _request_event(stack, t0)
        assert stack.mon.wait_for(lambda: len(stack.mon.decisions_for(eid)) >= 3, WAIT)
        stack.mr.kill()
        stack.mr.wait(30)
        t_kill = time.monotonic()
        assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
        assert fut.result().plan.poses, stack.log(stack.planner)[-3000:]
        end = _end(stack, t0, eid)
        if _arrival(stack, eid, "end") > t_kill:  # the kill came mid-episode
            break
    else:
        pytest.fail(f"every episode ({LONG_EPISODES} s) ended before the kill")
    assert end["stop_reason"] == "running_time" and end["stop_step"] == STEPS
    answered = end["decisions"]
    # the monitor saw at least 3 decisions before the kill; the planner may have got fewer of
    # them (a killed publisher's last samples in flight are lost), never all
    assert 1 <= answered < STEPS + 1
    assert (f"episode {eid}: the meta-reasoner answered {answered} of {STEPS + 1} steps"
            in stack.log(stack.planner))


def test_without_metareasoner_and_with_stale_decisions(make_stack, sample):
    """Arrays format (the compatibility option), where a decision can also be malformed."""
    ws, start, goal = sample
    stack = make_stack(metareasoner=False, planner_params=SHORT, message_format="arrays")
    assert stack.mon.node.count_publishers(proto.TOPIC_STOP) == 0
    path, _, t0 = _plan(stack, start, goal)
    assert path.poses
    first = _end(stack, t0)
    assert first["stop_reason"] == "running_time" and first["stop_step"] == STEPS
    log = stack.log(stack.planner)
    assert log.count("no meta-reasoner") == 1
    # decisions that must not stop the current episode: an earlier episode's, a future step's,
    # an unknown episode's, a malformed one, a duplicate of the earlier episode's
    pub = stack.mon.stop_publisher()
    assert stack.mon.wait_for(lambda: pub.get_subscription_count() >= 1, WAIT)
    t1 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    eid = _request_event(stack, t1)
    assert eid != first["episode_id"]
    assert stack.mon.wait_for(lambda: len(stack.mon.samples(eid)) >= 3, WAIT)
    malformed = proto.decision_msg(eid, 1, True)
    malformed.data = [float(eid), 1.0]
    for msg in (proto.decision_msg(first["episode_id"], 1, True),
                proto.decision_msg(first["episode_id"], 1, True),
                proto.decision_msg(eid, STEPS, True),
                proto.decision_msg(eid + 1000, 1, True),
                malformed):
        pub.publish(msg)
    assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
    assert fut.result().plan.poses
    end = _end(stack, t1, eid)
    assert end["stop_reason"] == "running_time" and end["stop_step"] == STEPS
    log = stack.mon.wait_for(lambda: (lambda text: text if "malformed decision" in text
                                      else None)(stack.log(stack.planner)), WAIT)
    assert log and "ignored a decision for step 50" in log
    assert "ignored a malformed decision: decision: expected 6 values" in log
    # the stop publisher made the planner think a meta-reasoner is there: warned once only
    assert log.count("no meta-reasoner") == 1


def test_metareasoner_started_after_the_planner_and_map(make_stack, sample):
    ws, start, goal = sample
    stack = make_stack(metareasoner=False)
    t0 = time.monotonic()
    stack.mr = stack.start("metareasoner_node", stack.mr_params, name="metareasoner_node_late")
    # the map is transient-local: the late meta-reasoner still gets it
    assert stack.mon.wait_status("metareasoner_node: map", "received", STARTUP, since=t0), \
        stack.log(stack.mr)[-3000:]
    mon = stack.mon
    assert mon.wait_for(lambda: mon.node.count_publishers(proto.TOPIC_STOP) >= 1
                        and mon.node.count_subscribers(proto.TOPIC_PROFILE) >= 2, WAIT)
    # The planner discovers the new participant on its own schedule (slower under load): an
    # episode that begins before it has matched the meta-reasoner runs to its running time.
    # A later one is stopped by it.
    ends = []
    for _ in range(10):
        path, _, t1 = _plan(stack, start, goal)
        assert path.poses
        ends.append(_end(stack, t1))
        if ends[-1]["stop_reason"] == "metareasoner":
            break
    assert ends[-1]["stop_reason"] == "metareasoner", ends
    assert all(e["stop_reason"] == "running_time" for e in ends[:-1]), ends
    # The first episode it stops may have begun while the two were still matching (its first
    # profile steps lost): it stops at the first step it saw at or after the policy's. The
    # next one is seen whole.
    assert ends[-1]["decision_step"] >= FIXED_TIME[W], ends
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    end = _end(stack, t1)
    assert end["stop_reason"] == "metareasoner" and end["decision_step"] == FIXED_TIME[W], end
    decisions = stack.mon.decisions_for(end["episode_id"])
    assert decisions and decisions[0].predicted_optimum > _line(goal, start)  # on the map


def test_metareasoner_survives_malformed_messages_and_says_why(make_stack, sample):
    """On the arrays (compatibility) format, where a message can be short or carry NaN ids."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from std_msgs.msg import Float64MultiArray

    ws, start, goal = sample
    stack = make_stack(message_format="arrays")
    mon = stack.mon
    prof_pub = mon.node.create_publisher(Float64MultiArray, proto.TOPIC_PROFILE,
                                         proto.PROFILE_QOS)
    ep_pub = mon.node.create_publisher(DiagnosticStatus, proto.TOPIC_EPISODE, proto.EPISODE_QOS)
    assert mon.wait_for(lambda: prof_pub.get_subscription_count() >= 2  # mr + monitor
                        and ep_pub.get_subscription_count() >= 2, WAIT)
    short = Float64MultiArray()
    short.data = [1.0, 2.0, 3.0]
    nan_id = proto.profile_msg(7, 0, STEPS, 0.0, 10.0, 10.0, 1.0)
    nan_id.data = [math.nan] + list(nan_id.data)[1:]
    wrong_name = proto.episode_msg("request", {"episode_id": 5})
    wrong_name.name = "somebody/else"
    no_id = DiagnosticStatus(name=proto.EPISODE_NAME, message="request")
    fake = 424242  # an episode whose start carries no usable first cost or steps
    fake_request = proto.episode_msg("request", {"episode_id": fake, "start": "a b c",
                                                 "goal": (1.0, 2.0)})
    fake_start = proto.episode_msg("start", {"episode_id": fake})
    fake_start.values = list(fake_start.values) + [KeyValue(key="first_cost", value="abc"),
                                                   KeyValue(key="steps", value="x")]
    for msg in (short, nan_id):
        prof_pub.publish(msg)
    for msg in (wrong_name, no_id, fake_request, fake_start):
        ep_pub.publish(msg)
    expected = ["ignored a profile message: profile sample: expected 7 values",
                "ignored a profile message: profile sample: episode_id, step and steps must be "
                "finite",
                "ignored an episode message: episode: status name is 'somebody/else'",
                "ignored an episode message: episode: no episode_id",
                f"episode {fake}: start without first_cost/steps"]
    log = mon.wait_for(lambda: (lambda text: text if all(e in text for e in expected)
                                else None)(stack.log(stack.mr)), WAIT)
    assert log, [e for e in expected if e not in stack.log(stack.mr)]
    assert "Traceback" not in log
    assert not [d for d in mon.decisions if d[1].episode_id in (fake, 7)]  # nothing decided
    # alive, and the next real episode is stopped by it at its step
    assert stack.mr.poll() is None
    path, _, t0 = _plan(stack, start, goal)
    assert path.poses
    end = _end(stack, t0)
    assert end["stop_reason"] == "metareasoner" and end["decision_step"] == FIXED_TIME[W]
