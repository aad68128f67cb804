"""The nodes' pure parts: built-in policies, model loading and its fail-fast checks, parameter
validation, the shipped YAML and launch file. No ROS context."""
import json
import os
import py_compile
import sys

import numpy as np
import pytest
import yaml

from metareason_ros.core.policies.base import EpisodeContext
from metareason_ros.core.policies import builtin as fallbacks
from metareason_ros.core import models as loading
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_fraction_policy_stops_at_its_share_of_the_running_time():
    p = fallbacks.FractionPolicy(0.3)
    p.reset(EpisodeContext(w=0.8, predicted_optimum=300.0, first_cost=700.0, steps=200))
    decisions = [p.decide(i, 700.0 - i) for i in range(201)]
    assert decisions.index(True) == 60 and all(decisions[60:])
    p.reset(EpisodeContext(w=0.8, predicted_optimum=300.0, first_cost=700.0, steps=50))
    assert [p.decide(i, 1.0) for i in (14, 15)] == [False, True]
    n = fallbacks.NeverStopPolicy()
    n.reset(EpisodeContext(0.8, 1.0, 2.0))
    assert not any(n.decide(i, 1.0) for i in range(201))
    with pytest.raises(ValueError):
        fallbacks.FractionPolicy(1.5)


def _fixed_time_file(model_dir, planner="RRTstar", method="fixed_time"):
    """A real model file, as `metareason train` writes one (fixed time: a w -> step table)."""
    from metareason_ros.core.policies.registry import save_policy
    from metareason_ros.core.policies.simple import FixedTimePolicy

    path = os.path.join(str(model_dir), "policies", planner, f"{method}.npz")
    return save_policy(FixedTimePolicy([0.5, 0.8], [30, 20]), path,
                       {"method": method, "planner": planner, "w": [0.5, 0.8]})


def test_builtin_policies_need_no_file(tmp_path):
    got = loading.load_policy("fraction", planner="RRTstar", w=0.8, model_dir=str(tmp_path),
                              fraction=0.4)
    assert got.name == "fraction" and not got.fallback and got.obj.fraction == 0.4
    got = loading.load_policy("none", planner="RRTstar", w=0.8, model_dir=str(tmp_path))
    assert got.name == "none" and not got.fallback


def test_auto_falls_back_only_without_files_and_says_so(tmp_path):
    got = loading.load_policy("auto", planner="RRTstar", w=0.8, model_dir=str(tmp_path),
                              fraction=0.25)
    assert got.fallback and got.name == "fraction" and got.obj.fraction == 0.25
    assert str(tmp_path / "policies" / "RRTstar") in got.note and "dos.npz" in got.note
    _fixed_time_file(tmp_path)
    got = loading.load_policy("auto", planner="RRTstar", w=0.8, model_dir=str(tmp_path))
    assert got.name == "fixed_time" and not got.fallback and "fixed_time.npz" in got.note
    got.obj.reset(EpisodeContext(w=0.8, predicted_optimum=1.0, first_cost=2.0, steps=50))
    assert [got.obj.decide(i, 1.5) for i in (19, 20)] == [False, True]
    # "auto" prefers ours (dos) and the paper's learned methods over a fixed time
    assert loading.AUTO_POLICIES[0] == "dos" and loading.AUTO_POLICIES[-1] == "fixed_time"
    # another planner's directory has no file: fallback again
    assert loading.load_policy("auto", planner="PRMstar", w=0.8,
                               model_dir=str(tmp_path)).fallback


def test_a_named_policy_without_its_file_fails_fast(tmp_path):
    with pytest.raises(loading.ModelLoadError, match=r"rnn.npz.*no such file"):
        loading.load_policy("rnn", planner="RRTstar", w=0.8, model_dir=str(tmp_path))
    with pytest.raises(loading.ModelLoadError, match="not a method"):
        loading.load_policy("rnnn", planner="RRTstar", w=0.8, model_dir=str(tmp_path))


def test_a_corrupt_model_file_fails_fast_even_under_auto(tmp_path):
    path = os.path.join(str(tmp_path), "policies", "RRTstar", "dos.npz")
    os.makedirs(os.path.dirname(path))
    with open(path, "wb") as f:
        f.write(b"PK\x03\x04 this is not a zip archive at all" * 10)
    _fixed_time_file(tmp_path)  # a good file further down the list must not hide the bad one
    with pytest.raises(loading.ModelLoadError, match=f"{path}.*(truncated|corrupt)"):
        loading.load_policy("auto", planner="RRTstar", w=0.8, model_dir=str(tmp_path))
    with pytest.raises(loading.ModelLoadError, match=f"model_file: .*{path}"):
        loading.load_policy("auto", planner="RRTstar", w=0.8, model_dir="/nonexistent",
                            model_file=path)


def test_a_model_file_of_another_format_version_fails_fast(tmp_path):
    from metareason_ros.core import modelfiles

    path = _fixed_time_file(tmp_path)
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    man = json.loads(str(arrays["__manifest__"]))
    man["format_version"] = modelfiles.FORMAT_VERSION + 1
    arrays["__manifest__"] = np.array(json.dumps(man))
    np.savez(path, **arrays)
    with pytest.raises(loading.ModelLoadError, match=f"{path}.*version"):
        loading.load_policy("fixed_time", planner="RRTstar", w=0.8, model_dir=str(tmp_path))


def test_normaliser_loading(tmp_path):
    got = loading.load_normaliser("straight_line", model_dir=str(tmp_path))
    assert got.name == "straight_line" and not got.fallback
    got = loading.load_normaliser("auto", model_dir=str(tmp_path))
    assert got.fallback and got.name == "geodesic" and "cnn.pt" in got.note
    with pytest.raises(loading.ModelLoadError, match=str(tmp_path / "normaliser" / "cnn")):
        loading.load_normaliser("cnn", model_dir=str(tmp_path))
    (tmp_path / "normaliser").mkdir()
    (tmp_path / "normaliser" / "cnn.pt").write_bytes(b"not torch")
    (tmp_path / "normaliser" / "cnn.json").write_text("{not json")
    for name in ("cnn", "auto"):  # a broken file is an error, not a silent fallback
        with pytest.raises(loading.ModelLoadError, match="cnn.json"):
            loading.load_normaliser(name, model_dir=str(tmp_path))
    with pytest.raises(loading.ModelLoadError, match="not one of"):
        loading.load_normaliser("hybridd", model_dir=str(tmp_path))


def test_default_model_dir_is_the_package_models():
    d = os.path.realpath(loading.default_model_dir())
    installed = os.path.join(sys.prefix, "share", "metareason_ros", "models")
    assert d in (os.path.realpath(os.path.join(ROOT, "models")), os.path.realpath(installed)), d
    # the shipped models themselves, not just a folder of that name
    assert os.path.isfile(os.path.join(d, "normaliser", "cnn.pt"))
    assert os.path.isfile(os.path.join(d, "policies", "RRTstar", "dos.npz"))


def test_planner_parameter_validation():
    from metareason_ros.nodes import planner_node as pn

    good = {name: (spec[0] if not hasattr(spec[0], "name") else None)
            for name, spec in pn.PARAMETERS.items()}
    assert pn.validate(good) is None
    for key, value, text in [
        ("planner", "RRTfoo", "planner"),
        ("planner_params", "rangee=5", "no parameter 'rangee'"),
        ("planner_params", "range", "key=value"),
        ("clock", "sundial", "clock"),
        ("footprint", [0.0, 0.0, 1.0, 1.0], "footprint"),
        ("footprint", [0.0, 0.0, 2.0, 2.0, 2.0, 0.0, 0.0, 3.0], "cross"),
        ("start", [1.0, 2.0], "start"),
        ("map_image.mode", "fancy", "mode"),
        ("map_image.origin", [0.0, 0.0, 0.5], "origin"),
    ]:
        bad = dict(good, **{key: value})
        reason = pn.validate(bad)
        assert reason and text in reason, (key, value, reason)
    assert pn.parse_planner_params("range=100, goal_bias=0.05") == {"range": "100",
                                                                    "goal_bias": "0.05"}


def test_shipped_config_matches_the_nodes_parameters():
    from metareason_ros.nodes import metareasoner_node as mn
    from metareason_ros.nodes import planner_node as pn

    with open(os.path.join(ROOT, "config", "metareason.yaml"), encoding="utf-8") as f:
        cfg = yaml.safe_load(f)

    def flat(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from flat(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}", v

    shared = dict(flat(cfg["/**"]["ros__parameters"]))  # the wildcard section: both nodes
    assert "footprint" in shared
    from metareason_ros.nodes._managed import LIFECYCLE_PARAMETERS

    for node, params in (("planner_node", {**LIFECYCLE_PARAMETERS, **pn.PARAMETERS}),
                         ("metareasoner_node", {**LIFECYCLE_PARAMETERS, **mn.PARAMETERS})):
        values = {**shared, **dict(flat(cfg[f"/**/{node}"]["ros__parameters"]))}
        assert set(values) <= set(params), set(values) - set(params)
        for k, v in values.items():
            default = params[k][0]
            if not hasattr(default, "name"):  # declared with a value: same type and value
                assert type(v) is type(default) and v == default, (node, k, v, default)


def test_launch_file_compiles_and_declares_every_argument_of_the_launch_plan():
    """launch / launch_ros have no PyPI wheels: the file is compiled, and its structure read,
    while what it starts is metareason_ros.launch_plan's (tested below)."""
    import ast

    from metareason_ros.launch_plan import LAUNCH_ARGUMENTS

    path = os.path.join(ROOT, "launch", "metareason.launch.py")
    py_compile.compile(path, doraise=True)
    tree = ast.parse(open(path, encoding="utf-8").read())
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert {"LAUNCH_ARGUMENTS", "node_specs", "DeclareLaunchArgument", "OpaqueFunction"} <= names
    funcs = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in funcs
    assert len({a[0] for a in LAUNCH_ARGUMENTS}) == len(LAUNCH_ARGUMENTS) == 11


def _spec(specs, name):
    return next(s for s in specs if s["name"] == name)


def test_launch_plan_per_argument(tmp_path):
    from metareason_ros.launch_plan import node_specs

    base = node_specs({"params_file": "p.yaml"}, bond_available=True)
    assert [s["name"] for s in base] == ["planner_node", "metareasoner_node"]
    for s in base:
        # standalone (no manager): the nodes bring themselves up
        assert s["parameters"] == ["p.yaml", {"autostart_node": True}] and s["remappings"] == []
        assert s["namespace"] == "" and s["arguments"] == ["--ros-args", "--log-level", "info"]
    got = node_specs({"params_file": "p.yaml", "w": "0.6", "policy": "dos",
                      "planner": "PRMstar", "namespace": "robot1", "log_level": "debug",
                      "footprint": "[-0.25, -0.2], [0.25, -0.2], [0.25, 0.2]"},
                     bond_available=True)
    pl, mr = _spec(got, "planner_node"), _spec(got, "metareasoner_node")
    fp = [-0.25, -0.2, 0.25, -0.2, 0.25, 0.2]
    assert pl["parameters"][1] == {"planner": "PRMstar", "footprint": fp,
                                   "autostart_node": True}
    assert mr["parameters"][1] == {"w": 0.6, "policy": "dos", "planner": "PRMstar",
                                   "footprint": fp, "autostart_node": True}
    assert pl["namespace"] == mr["namespace"] == "robot1"
    assert pl["arguments"][-1] == "debug"
    costmap = node_specs({"costmap": "true"}, bond_available=True)
    for s in costmap:
        assert s["remappings"] == [("map", "global_costmap/costmap"),
                                   ("map_updates", "global_costmap/costmap_updates")]
        assert s["parameters"][1]["map_kind"] == "costmap"
    managed = node_specs({"managed": "true", "map": "m.yaml"}, bond_available=False)
    assert [s["name"] for s in managed] == ["planner_node", "metareasoner_node", "map_server",
                                            "lifecycle_manager_metareason"]
    lm = _spec(managed, "lifecycle_manager_metareason")["parameters"][0]
    assert lm == {"autostart": True, "bond_timeout": 0.0,
                  "node_names": ["map_server", "planner_node", "metareasoner_node"]}
    assert _spec(managed, "planner_node")["parameters"][1] == {"autostart_node": False}
    assert _spec(managed, "map_server")["parameters"] == [{"yaml_filename": "m.yaml"}]
    only_map = node_specs({"map": "m.yaml"}, bond_available=True)
    lm = _spec(only_map, "lifecycle_manager_metareason")["parameters"][0]
    assert lm["node_names"] == ["map_server"] and lm["bond_timeout"] == 4.0
    assert _spec(only_map, "planner_node")["parameters"][1] == {"autostart_node": True}
    params = tmp_path / "p.yaml"
    params.write_text("/**/planner_node:\n  ros__parameters:\n    running_time: 2.5\n"
                      "/**:\n  ros__parameters:\n    robot_radius: 0.3\n")
    renamed = node_specs({"planner_server": "true", "params_file": str(params)},
                         bond_available=True)[0]["parameters"][0]
    assert renamed != str(params)
    doc = yaml.safe_load(open(renamed, encoding="utf-8"))
    assert doc["/**/planner_server"] == doc["/**/planner_node"] == {
        "ros__parameters": {"running_time": 2.5}}
    assert doc["/**"] == {"ros__parameters": {"robot_radius": 0.3}}
    nav2 = node_specs({"planner_server": "true", "managed": "true"}, bond_available=True)
    assert [s["name"] for s in nav2] == ["planner_server", "metareasoner_node",
                                         "lifecycle_manager_metareason"]
    assert nav2[0]["parameters"][1] == {"autostart_node": False, "planner_server_mode": True}
    assert _spec(nav2, "lifecycle_manager_metareason")["parameters"][0]["node_names"] == [
        "planner_server", "metareasoner_node"]
    with pytest.raises(ValueError, match="unknown launch arguments"):
        node_specs({"nope": "1"}, bond_available=True)
    with pytest.raises(ValueError, match="footprint"):
        node_specs({"footprint": "a b c"}, bond_available=True)


def test_a_model_file_of_another_planner_and_a_w_out_of_range_are_refused(tmp_path):
    path = _fixed_time_file(tmp_path, planner="PRMstar")
    got = loading.load_policy("auto", planner="PRMstar", w=0.8, model_dir="", model_file=path)
    assert got.name == "fixed_time"
    with pytest.raises(loading.ModelLoadError, match=f"model_file: {path}: trained for planner "
                                                     "'PRMstar', not 'RRTstar'"):
        loading.load_policy("auto", planner="RRTstar", w=0.8, model_dir="", model_file=path)
    for w in (0.0, 1.0):  # U = w q - (1 - w) t: a trained policy needs 0 < w < 1
        with pytest.raises(loading.ModelLoadError, match="w: .* strictly between 0 and 1"):
            loading.load_policy("auto", planner="PRMstar", w=w, model_dir=str(tmp_path))
        assert loading.load_policy("fraction", planner="PRMstar", w=w, model_dir="").name == \
            "fraction"  # the built-ins take any w in [0, 1]


def test_budget_note_says_when_an_episode_runs_another_budget_than_the_policy_learned():
    from metareason_ros.core.policies import load_policy_for
    from metareason_ros.core.models import budget_note, default_model_dir

    dos = load_policy_for(default_model_dir(), "dos", "RRTstar", 0.8)
    trained = dos.manifest["data"]["running_time"]
    assert trained == 1.0  # the shipped models learned 1 s profiles
    assert budget_note(dos, 1.0) == ""
    note = budget_note(dos, 3.0, default_model_dir())
    assert "trained for a 1 s budget" in note and "runs 3 s" in note
    assert "No dos model for 3 s" in note and "budgets/3s/policies" in note  # where one goes
    from metareason_ros.core.policies.builtin import FractionPolicy

    assert budget_note(FractionPolicy(0.5), 5.0) == ""  # a built-in rule learned no budget


def test_budget_model_dirs_are_found_by_their_running_time(tmp_path):
    from metareason_ros.core.models import budget_model_dir, budget_model_dirs

    for name in ("5s", "2.5s", "budget7", "0s"):
        (tmp_path / "budgets" / name).mkdir(parents=True)
    (tmp_path / "budgets" / "9s").write_text("a file, not a model set")
    found = budget_model_dirs(str(tmp_path))
    assert found == {2.5: str(tmp_path / "budgets" / "2.5s"), 5.0: str(tmp_path / "budgets" / "5s")}
    assert budget_model_dir(str(tmp_path), 5.03) == found[5.0]  # within 1%
    assert budget_model_dir(str(tmp_path), 5.1) is None
    assert budget_model_dir(str(tmp_path), 0.0) is None
    assert budget_model_dirs(str(tmp_path / "nowhere")) == {}
