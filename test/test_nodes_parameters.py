"""End to end over DDS (the node stacks: _node_stack.py; their fixtures: conftest.py).

Parameters: a change takes effect at the next episode, bad values are rejected naming
the parameter (set at run time, or at start-up: exit 2), and the shipped params file
reaches a node under a namespace.
"""
import time

import pytest
import yaml

from _node_stack import (RUNNING_TIME, FIXED_TIME, W, LONG_EPISODES, CALL_TIMEOUT, WAIT, STARTUP,
                         CONFIG, new_domain, _plan, _end, _arrival, _request_event)
from metareason_ros.testing import harness


def test_parameter_change_takes_effect_at_the_next_episode(stack, bundled):
    ws, start, goal = bundled
    # a long episode (the stop at step 10 of its running time's work) during which w changes.
    # How long the change takes is the machine's business: an episode that ended before it
    # landed proves nothing and runs again with a longer running time (LONG_EPISODES)
    for running_time in LONG_EPISODES:
        assert stack.set_parameters("planner_node", {"running_time": running_time}) == \
            [(True, "")]
        assert stack.set_parameters("metareasoner_node", {"w": W}) == [(True, "")]
        t0 = time.monotonic()
        fut = stack.mon.call_async(stack.mon.request(start, goal))
        eid = _request_event(stack, t0)
        assert stack.mon.wait_for(lambda: len(stack.mon.decisions_for(eid)) >= 1, WAIT)
        assert stack.set_parameters("metareasoner_node", {"w": 0.5}) == [(True, "")]
        t_set = time.monotonic()
        bad = stack.set_parameters("metareasoner_node", {"w": 1.5})
        assert bad and not bad[0][0] and "Parameter w out of range" in bad[0][1]
        assert stack.mon.wait_for(fut.done, CALL_TIMEOUT)
        end = _end(stack, t0, eid)
        if _arrival(stack, eid, "end") > t_set:  # the change landed mid-episode
            break
    else:
        pytest.fail(f"every episode ({LONG_EPISODES} s) ended before the change landed")
    assert end["decision_step"] == FIXED_TIME[W]  # this episode: as it began
    assert stack.set_parameters("planner_node", {"running_time": RUNNING_TIME}) == \
        [(True, "")]
    path, _, t1 = _plan(stack, start, goal)
    assert path.poses
    assert _end(stack, t1)["decision_step"] == FIXED_TIME[0.5]  # the next one


def test_invalid_planner_parameters_are_rejected(stack, tmp_path):
    bad = stack.set_parameters("planner_node", {"planner": "RRTfoo"})
    assert bad and not bad[0][0] and "RRTfoo" in bad[0][1]
    bad = stack.set_parameters("planner_node", {"planner_params": "rangee=3"})
    assert bad and not bad[0][0] and "rangee" in bad[0][1]
    bad = stack.set_parameters("planner_node", {"running_time": -1.0})
    assert bad and not bad[0][0] and "running_time" in bad[0][1]
    bad = stack.set_parameters("planner_node", {"clock": "sundial"})
    assert bad and not bad[0][0] and "clock" in bad[0][1]
    bad = stack.set_parameters("planner_node", {"frame_id": "odom"})
    assert bad and not bad[0][0]  # read-only
    ok = stack.set_parameters("planner_node", {"running_time": RUNNING_TIME})
    assert ok == [(True, "")]
    # at start-up: exit 2 with the reason, no traceback (on a domain of their own)
    domain = new_domain()
    cases = (({"running_time": -1.0}, "running_time"), ({"planner": "RRTfoo"}, "RRTfoo"))
    procs = [harness.start_node("planner_node", domain, params,
                                log_path=str(tmp_path / f"bad_{text}.log"))
             for params, text in cases]
    for proc, (params, text) in zip(procs, cases):
        assert proc.wait(STARTUP) == 2
        out = harness.read_log(proc)
        assert text in out and "Traceback" not in out, out


@pytest.mark.parametrize("node", ["planner_node", "metareasoner_node"])
def test_bad_map_image_parameters_are_rejected_naming_the_parameter(stack, tmp_path, node):
    cases = [({"map_image.mode": "fancy"}, "map_image.mode"),
             ({"map_image.origin": [0.0, 0.0, 0.5]}, "map_image.origin"),
             ({"map_image.free_thresh": 0.9}, "map_image.free_thresh"),
             ({"map_image.resolution": 0.0}, "map_image.resolution")]
    for values, name in cases:
        res = stack.set_parameters(node, values)
        assert res and not res[0][0] and name in res[0][1], (values, res)
    # at start-up: exit 2 naming the parameter, no traceback
    domain = new_domain()
    procs = [harness.start_node(node, domain, {"policy": "fraction", **values}
                                if node == "metareasoner_node" else values,
                                log_path=str(tmp_path / f"{node}_{i}.log"))
             for i, (values, _) in enumerate(cases)]
    for proc, (values, name) in zip(procs, cases):
        assert proc.wait(STARTUP) == 2, harness.read_log(proc)[-2000:]
        out = harness.read_log(proc)
        assert name in out and "Traceback" not in out, out


def test_shipped_params_file_reaches_a_namespaced_node(make_stack, tmp_path):
    """The params file's node sections are keyed /**/<node>: a node under a namespace (the launch
    file's namespace:=robot1) still gets them (a plain 'metareasoner_node:' key would not match
    /robot1/metareasoner_node and the edited values would silently be the defaults)."""
    stack = make_stack(planner=False, metareasoner=False, ready=False)  # a monitor alone
    cfg = yaml.safe_load(open(CONFIG, encoding="utf-8"))
    cfg["/**/metareasoner_node"]["ros__parameters"].update(
        {"levels": 17, "policy": "fraction", "normaliser": "straight_line"})
    edited = tmp_path / "robot1.yaml"
    edited.write_text(yaml.safe_dump(cfg))
    t0 = time.monotonic()
    proc = harness.start_node("metareasoner_node", stack.domain, params_file=str(edited),
                              namespace="/robot1", log_path=str(tmp_path / "mr_robot1.log"))
    try:
        def config():
            for t, arr in stack.mon.diagnostics:
                for st in arr:
                    values = {kv.key: kv.value for kv in st.values}
                    if t >= t0 and st.name == "metareasoner_node: config" \
                            and values.get("levels") == "17":
                        return st, values
            return None
        got = stack.mon.wait_for(config, STARTUP)
        assert got is not None, harness.read_log(proc)[-3000:]
        st, values = got
        assert st.message == "policy fraction, normaliser straight_line"
        assert stack.mon.wait_for(lambda: ("metareasoner_node", "/robot1") in
                                  stack.mon.node.get_node_names_and_namespaces(), WAIT)
    finally:
        code = harness.stop_node(proc)
    assert code == 0  # SIGINT: a clean exit
