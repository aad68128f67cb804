"""Which model file decides an episode of k planner instances (core/models.py), per planner.

The chain of sets is ``models/instances/<k'>`` for k' <= k, nearest first, down to the
single-run set; per (planner, method) the nearest set holding that method's file decides, and
``policy: auto`` never lands on a baseline while a learned file for the planner exists anywhere
in the chain. Checked on the shipped models (pure functions) and through a real
metareasoner_node process answering the planner's episode events over DDS.
"""
import os
import shutil
import signal
import time

import pytest

from metareason_ros.core.models import (instances_model_chain, load_policy,
                                        load_policy_from_sets)
from metareason_ros.nodes import protocol as proto
from metareason_ros.testing import harness

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = os.path.join(ROOT, "models")
PLANNERS = ("RRTstar", "PRMstar", "LazyPRMstar")


def _sets(model_dir, k):
    return [(f"k{j}", d) for j, d in instances_model_chain(model_dir, k)]


def _expected(k, planner):
    """What the shipped layout holds: DOS for k = 2 and 4 for RRT* and PRM*, for k = 4 for Lazy
    PRM* (no learned k = 2 file: the single-run DOS); k = 3 has no set (k = 2's, then 1)."""
    if k == 4:
        return os.path.join(MODELS, "instances", "4", "policies", planner, "dos.npz")
    if planner == "LazyPRMstar":
        return os.path.join(MODELS, "policies", planner, "dos.npz")
    return os.path.join(MODELS, "instances", "2", "policies", planner, "dos.npz")


@pytest.mark.parametrize("k", [2, 3, 4])
@pytest.mark.parametrize("planner", PLANNERS)
def test_the_shipped_chain_picks_a_learned_file_per_planner(k, planner):
    loaded = load_policy_from_sets("auto", planner=planner, w=0.8, sets=_sets(MODELS, k))
    assert loaded.name == "dos" and not loaded.fallback
    assert loaded.note.endswith(f"from {_expected(k, planner)}"), loaded.note


def test_the_chain_runs_from_k_down_to_the_single_run_set(tmp_path):
    for k in ("2", "4", "7"):
        (tmp_path / "instances" / k / "policies").mkdir(parents=True)
    base = str(tmp_path)
    assert instances_model_chain(base, 5) == [
        (4, os.path.join(base, "instances", "4")), (2, os.path.join(base, "instances", "2")),
        (1, base)]
    assert instances_model_chain(base, 1) == [(1, base)]
    with pytest.raises(ValueError, match="instances"):
        instances_model_chain(base, 0)


def test_a_baseline_in_a_nearer_set_never_beats_a_learned_file_further_down(tmp_path):
    """k = 2 holds only best_fixed_time for RRT*, the single-run set DOS: auto takes DOS; a
    method asked by name comes from the nearest set that has it."""
    base = tmp_path / "models"
    near = base / "instances" / "2" / "policies" / "RRTstar"
    far = base / "policies" / "RRTstar"
    near.mkdir(parents=True)
    far.mkdir(parents=True)
    src = os.path.join(MODELS, "policies", "RRTstar")
    shutil.copy(os.path.join(src, "best_fixed_time.npz"), near / "best_fixed_time.npz")
    shutil.copy(os.path.join(src, "dos.npz"), far / "dos.npz")
    shutil.copy(os.path.join(src, "best_fixed_time.npz"), far / "best_fixed_time.npz")
    sets = _sets(str(base), 2)
    auto = load_policy_from_sets("auto", planner="RRTstar", w=0.8, sets=sets)
    assert auto.name == "dos" and auto.note == f"k1: 'dos' from {far / 'dos.npz'}"
    named = load_policy_from_sets("best_fixed_time", planner="RRTstar", w=0.8, sets=sets)
    assert named.note == f"k2: 'best_fixed_time' from {near / 'best_fixed_time.npz'}"
    # the one-set loader, given the nearest set alone, lands on the baseline: what the chain fixes
    assert load_policy("auto", planner="RRTstar", w=0.8,
                       model_dir=str(base / "instances" / "2")).name == "best_fixed_time"
    # a planner with no file anywhere: the built-in fraction policy, said
    none = load_policy_from_sets("auto", planner="PRMstar", w=0.8, sets=sets)
    assert none.name == "fraction" and none.fallback


@pytest.mark.slow
def test_the_node_decides_k_instance_episodes_with_the_chains_file(tmp_path):
    """metareasoner_node (shipped models, policy auto) answering a planner's episode events for
    each planner and k = 2, 3, 4: each episode's policy_note names the file of the chain."""
    domain = harness.pick_domain_id(30, 90)
    proc = harness.start_node("metareasoner_node", domain,
                              {"policy": "auto", "normaliser": "straight_line"},
                              log_path=str(tmp_path / "mr.log"))
    mon = harness.Monitor(domain, "episode_source")
    pub = mon.node.create_publisher(type(proto.episode_msg("request", {"episode_id": 1})),
                                    proto.TOPIC_EPISODE, proto.EPISODE_QOS)
    try:
        assert mon.lifecycle("metareasoner_node", timeout=120.0) == "active", \
            harness.read_log(proc)
        eid = 7000
        for k in (2, 3, 4):
            for planner in PLANNERS:
                eid += 1
                t0 = time.monotonic()
                pub.publish(proto.episode_msg("request", {
                    "episode_id": eid, "planner": planner, "instances": k, "steps": 200,
                    "running_time_s": 1.0, "start": (10.0, 10.0, 0.0),
                    "goal": (400.0, 400.0, 0.0)}))

                def note(eid=eid):
                    for _, st in mon.statuses("metareasoner_node: episode", t0):
                        values = {kv.key: kv.value for kv in st.values}
                        if values.get("episode_id") == str(eid):
                            return values
                    return None

                assert mon.wait_for(lambda: note() is not None, 30.0), harness.read_log(proc)
                values = note()
                assert values["policy"] == "dos", (k, planner, values)
                assert _expected(k, planner) in values["policy_note"], (k, planner, values)
        log = harness.read_log(proc)
        for k in (2, 3, 4):  # one log line per (planner, k), naming the file
            for planner in PLANNERS:
                assert log.count(f"{k} instances, planner {planner}: policy dos") == 1, log
    finally:
        code = harness.stop_node(proc, signal.SIGINT)
        mon.close()
    assert code == 0, harness.read_log(proc)
