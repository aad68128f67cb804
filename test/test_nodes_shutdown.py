"""End to end over DDS (the node stacks: _node_stack.py; their fixtures: conftest.py).

Shutdown on SIGTERM: a plan still in phase 1 is CANCELED, one mid-episode is answered,
the worker is closed and both nodes exit 0.
"""
import os
import signal
import time

import pytest

from _node_stack import STEPS, LONG_EPISODES, WAIT, _end, _request_event, _failure, _closed_stack
from _procs import children
from metareason_ros.testing import harness


def test_sigterm_before_a_first_solution_is_canceled(make_stack, sample):
    """A plan still in phase 1 (no route: it would search its 600 s of work) when SIGTERM
    comes: answered at once with an empty path and CANCELED, and the node exits 0."""
    ws, start, goal = sample
    stack = _closed_stack(make_stack, ws, phase1_time=600.0)
    t1 = time.monotonic()
    fut = stack.mon.call_async(stack.mon.request(start, goal))
    eid = _request_event(stack, t1)
    assert harness.stop_node(stack.planner, signal.SIGTERM, timeout=60.0) == 0
    assert stack.mon.wait_for(fut.done, WAIT)
    assert not fut.result().plan.poses
    st = _failure(stack, t1, "CANCELED")
    assert "planning was stopped before a first solution" in st.message
    end = _end(stack, t1, eid)
    assert end["status"] == "no_solution" and end["stop_reason"] == "stopped_in_phase1"
    out = stack.log(stack.planner)
    assert "Traceback" not in out and "shutting down" in out


def test_nodes_shut_down_cleanly_on_sigterm(make_stack, sample):
    """SIGTERM (what `ros2 launch` and systemd send): mid-episode, the planner stops the plan,
    still answers it, closes its worker and exits 0; the meta-reasoner exits 0 too."""
    ws, start, goal = sample
    # an episode that ran to its end before the SIGTERM arrived proves nothing: again, on a
    # stack of its own, with four times the running time
    for running_time in (4 * t for t in LONG_EPISODES):
        stack = make_stack(planner_params={"running_time": running_time},
                           mr_params={"policy": "none"})
        workers = children(stack.planner.pid)
        assert len(workers) == 1
        t0 = time.monotonic()
        fut = stack.mon.call_async(stack.mon.request(start, goal))
        eid = _request_event(stack, t0)
        assert stack.mon.wait_for(lambda: len(stack.mon.samples(eid)) >= 2, WAIT)
        assert harness.stop_node(stack.planner, signal.SIGTERM, timeout=60.0) == 0
        assert harness.stop_node(stack.mr, signal.SIGTERM, timeout=60.0) == 0
        assert stack.mon.wait_for(fut.done, WAIT)  # the stopped plan was still answered
        assert fut.result().plan.poses
        end = _end(stack, t0, eid)
        if end["stop_reason"] != "running_time":  # the SIGTERM came mid-episode
            break
    else:
        pytest.fail(f"every episode ended before the SIGTERM ({running_time} s at most)")
    assert end["stop_reason"] == "shutdown" and end["stop_step"] < STEPS
    assert not os.path.exists(f"/proc/{workers[0]}"), "the planning worker outlived its node"
    for proc in (stack.planner, stack.mr):
        out = stack.log(proc)
        assert "Traceback" not in out and "exception" not in out.lower(), out[-3000:]
        assert "shutting down" in out or proc is stack.mr
