"""End to end over DDS (the node stacks: _node_stack.py; their fixtures: conftest.py).

The meta-reasoner's models: fail-fast on bad model files, the shipped models (DOS and the
CNN) deciding inside the node, an episode of b s decided by the models/budgets/<b>s set.
"""
import os

import pytest

from _node_stack import (RUNNING_TIME, STEPS, FIXED_TIME, FIXED_TIME_2S, W, WAIT, STARTUP, MODELS,
                         new_domain, write_models, _plan, _end, _line)
from metareason_ros.testing import harness


def test_metareasoner_fails_fast_on_a_bad_model_file(tmp_path):
    from _payloads import cnn_files, policy_npz

    good = write_models(str(tmp_path / "good"))
    with open(os.path.join(good, "policies", "RRTstar", "fixed_time.npz"), "rb") as f:
        data = f.read()
    corrupt = tmp_path / "policies" / "RRTstar" / "dos.npz"
    corrupt.parent.mkdir(parents=True)
    corrupt.write_bytes(data[:len(data) // 2])  # a truncated copy of a good file
    missing = str(tmp_path / "policies" / "RRTstar" / "rnn.npz")
    # model files that carry a pickle payload: refused, and the payload never runs
    marker = tmp_path / "payload_ran"
    pickled_policy = policy_npz(tmp_path / "pickled" / "policies" / "RRTstar" / "dos.npz",
                                marker)
    pickled_cnn = cnn_files(tmp_path / "pickled_cnn", marker)
    cases = [({"policy": "rnn", "model_dir": str(tmp_path)}, missing, "no such file"),
             ({"policy": "auto", "model_dir": str(tmp_path)}, str(corrupt), "corrupt"),
             ({"policy": "fraction", "model_dir": str(tmp_path), "normaliser": "cnn"},
              str(tmp_path / "normaliser" / "cnn"), "no "),
             ({"policy": "fraction", "footprint": [0.0, 0.0, 1.0, 0.0]}, "footprint",
              "at least 3"),
             # the shipped CNN learned the L shape: refused by name for another robot
             ({"policy": "fraction", "normaliser": "cnn",
               "footprint": [-0.25, -0.2, 0.25, -0.2, 0.25, 0.2, -0.25, 0.2]},
              "normaliser 'cnn'", "not of this robot's"),
             ({"policy": "dos", "model_dir": str(tmp_path / "pickled")}, pickled_policy,
              "without pickle"),
             ({"policy": "fraction", "normaliser": "cnn",
               "model_dir": str(tmp_path / "pickled_cnn")}, pickled_cnn,
              "cannot load the weights")]
    domain = new_domain()
    procs = [harness.start_node("metareasoner_node", domain, params,
                                log_path=str(tmp_path / f"mr_{i}.log"))
             for i, (params, _, _) in enumerate(cases)]  # in parallel: each imports torch
    # the params file's wildcard section reaches the node (a bad footprint there stops it)
    wildcard = tmp_path / "wildcard.yaml"
    wildcard.write_text("/**:\n  ros__parameters:\n    footprint: [0.0, 0.0, 1.0, 0.0]\n")
    procs.append(harness.start_node("metareasoner_node", domain, {"policy": "fraction"},
                                    params_file=str(wildcard),
                                    log_path=str(tmp_path / "mr_wildcard.log")))
    cases.append(({}, "footprint", "at least 3"))
    for proc, (params, path, text) in zip(procs, cases):
        assert proc.wait(STARTUP) == 2
        out = harness.read_log(proc)
        assert path in out and text in out and "Traceback" not in out, out
    assert not marker.exists(), "a model file's pickle payload ran"


def test_shipped_models_plan_inside_the_nodes(make_stack, bundled):
    """The package's models/ (found by default): the DOS policy and the CNN normaliser run in
    the meta-reasoner process; its predicted optimum is the CNN's on this map, and its decisions
    are the DOS policy's on the profile the planner published."""
    from metareason_ros.core.normalise.named import load_normaliser
    from metareason_ros.core.policies import EpisodeContext, load_policy_for

    ws, start, goal = bundled  # the bundled sample map, as `metareason demo` publishes it
    stack = make_stack(ws=ws, mr_params={"model_dir": None, "policy": "auto",
                                         "normaliser": "auto"})
    config = [s for _, s in stack.mon.statuses("metareasoner_node: config")]
    assert config, stack.logs()
    cfg = {kv.key: kv.value for kv in config[-1].values}
    assert config[-1].message == "policy dos, normaliser cnn", cfg
    assert config[-1].level == config[-1].OK, cfg  # not WARN: no built-in stand-in runs
    assert cfg["model_dir"] == MODELS
    path, _, t0 = _plan(stack, start, goal)
    assert path.poses
    end = _end(stack, t0)
    eid = end["episode_id"]
    ep = stack.mon.wait_for(lambda: [s for _, s in stack.mon.statuses(
        "metareasoner_node: episode") if {kv.key: kv.value for kv in s.values}.get(
        "episode_id") == str(eid)], WAIT)
    assert ep, stack.logs()
    info = {kv.key: kv.value for kv in ep[-1].values}
    assert info["policy"] == "dos" and info["normaliser"] == "cnn"
    assert info["normaliser_method"] == "cnn"  # the CNN predicted, no fallback
    assert "auto: chose 'dos'" in info["policy_note"]
    # the CNN's prediction for this map, start and goal, as this process makes it
    cnn = load_normaliser("cnn", MODELS)
    events = stack.mon.episode_events(eid)
    # the planner names its map by its obstacles' hash: the one this process computes
    assert events["request"]["map_fingerprint"] == ws.fingerprint()
    predicted = cnn.predict(ws, events["request"]["start"], events["request"]["goal"])
    decisions = stack.mon.wait_for(lambda: stack.mon.decisions_for(eid), WAIT)
    assert decisions[0].predicted_optimum == pytest.approx(predicted, rel=1e-5)
    assert predicted != pytest.approx(_line(goal, start), rel=1e-3)  # not the straight line
    # replay the published profile through the shipped DOS policy: the same decisions
    samples = stack.mon.wait_for(lambda: (lambda s: s if len(s) == end["stop_step"] + 1
                                          else None)(stack.mon.samples(eid)), WAIT)
    assert samples
    policy = load_policy_for(MODELS, "dos", "RRTstar", W)
    policy.reset(EpisodeContext(w=W, predicted_optimum=decisions[0].predicted_optimum,
                                first_cost=events["start"]["first_cost"], steps=STEPS,
                                levels=30, running_time=RUNNING_TIME))
    by_step = {d.step: d.stop for d in decisions}
    replay, stopped = {}, False
    for s in samples:
        if s.step not in by_step:
            continue
        stopped = stopped or bool(policy.decide(s.step, s.cost))
        replay[s.step] = stopped
    assert replay == {k: by_step[k] for k in replay} and len(replay) == len(by_step)
    if end["stop_reason"] == "metareasoner":
        assert end["decision_step"] == min(k for k, v in by_step.items() if v)
    else:  # no stop before the end; one for the last step itself comes after the run ended
        assert end["stop_reason"] == "running_time"
        stops = [k for k, v in by_step.items() if v]
        assert not stops or min(stops) == end["stop_step"], (stops, end["stop_step"])


def _episode_info(stack, eid) -> dict:
    """The meta-reasoner's /diagnostics status of episode ``eid``, as a dict."""
    ep = stack.mon.wait_for(lambda: [s for _, s in stack.mon.statuses(
        "metareasoner_node: episode") if {kv.key: kv.value for kv in s.values}.get(
        "episode_id") == str(eid)], WAIT)
    assert ep, stack.logs()
    return {kv.key: kv.value for kv in ep[-1].values}


def test_an_episode_is_decided_by_the_models_of_its_budget(make_stack, sample, tmp_path):
    """<model_dir>/budgets/<b>s holds the models for a b s budget: an episode that runs b s is
    decided by them, one of another budget by the model_dir's own."""
    _, start, goal = sample
    models = write_models(str(tmp_path / "models"))
    write_models(models, FIXED_TIME_2S, os.path.join("budgets", "2s"))
    stack = make_stack(mr_params={"model_dir": models}, planner_params={"running_time": 2.0})
    path, _, t0 = _plan(stack, start, goal)
    assert path.poses
    end = _end(stack, t0)
    assert end["stop_reason"] == "metareasoner" and end["decision_step"] == FIXED_TIME_2S[W], end
    info = _episode_info(stack, end["episode_id"])
    assert info["policy"] == "fixed_time"
    assert f"the 2 s models ({os.path.join(models, 'budgets', '2s')})" in info["policy_note"]
    # an episode of another budget: the model_dir's own set
    assert stack.set_parameters("planner_node", {"running_time": RUNNING_TIME}) == \
        [(True, "")]
    path, _, t1 = _plan(stack, start, goal)
    end = _end(stack, t1)
    assert end["decision_step"] == FIXED_TIME[W], end
    assert "2 s models" not in _episode_info(stack, end["episode_id"])["policy_note"]
