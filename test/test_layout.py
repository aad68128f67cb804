"""The package's layout rules, read from the source: rooms by when code runs, no circles.

- the live library (core/) and the nodes never import the offline library, the test support
  or the CLI; core/ never imports rclpy or any ROS package;
- the import graph of the package's modules (imports inside functions included) has no circle;
- module names are unique across the package; no test file is over 600 lines;
- the nodes' YAML file states the defaults of core/defaults.py.
"""
import ast
import os
import re

import pytest
import yaml

from metareason_ros.core import defaults

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "metareason_ros")
# ROS client libraries and messages; ament_index_python (a file lookup of the install prefix,
# no ROS context) may help core/models.py find the installed models
ROS = re.compile(r"^(rclpy|rcl_interfaces|tf2_\w+|bond|\w+_msgs|\w+_srvs|rosidl\w*)$")


def modules() -> dict:
    """{dotted module name: path} of every module of the package."""
    out = {}
    for dirpath, _dirs, files in os.walk(PKG):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(dirpath, f)
                name = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
                out[name[:-len(".__init__")] if name.endswith(".__init__") else name] = path
    return out


def imports_of(path: str, name: str, known) -> set:
    """Every module an import statement of ``path`` names (anywhere in the file): package
    modules resolved to the deepest existing module, others by their top-level name."""
    is_pkg = path.endswith("__init__.py")
    out = set()
    for node in ast.walk(ast.parse(open(path, encoding="utf-8").read())):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = name.split(".")[:None if is_pkg else -1]
                parts = parts[:len(parts) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            targets = [f"{base}.{a.name}" for a in node.names] + [base]
        for t in targets:
            if t.split(".")[0] == "metareason_ros":
                while t and t not in known:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    out.add(t)
            else:
                out.add(t.split(".")[0])
    return out


@pytest.fixture(scope="module")
def graph():
    mods = modules()
    return {m: imports_of(p, m, mods) for m, p in mods.items()}


def under(mod: str, *rooms: str) -> bool:
    return any(mod == f"metareason_ros.{r}" or mod.startswith(f"metareason_ros.{r}.")
               for r in rooms)


def test_live_code_never_imports_offline_code(graph):
    bad = sorted(f"{m} -> {t}" for m, ts in graph.items() if under(m, "core", "nodes")
                 for t in ts if under(t, "offline", "testing", "cli"))
    assert not bad, "live code imports offline, test-support or CLI code:\n" + "\n".join(bad)


def test_core_imports_no_ros(graph):
    bad = sorted(f"{m} -> {t}" for m, ts in graph.items() if under(m, "core")
                 for t in ts if ROS.match(t))
    assert not bad, "the ROS-free core imports ROS:\n" + "\n".join(bad)


def test_the_import_graph_has_no_circle(graph):
    edges = {m: {t for t in ts if t in graph} for m, ts in graph.items()}
    state, circles = {}, []

    def visit(m, stack):
        state[m] = 1
        stack.append(m)
        for t in sorted(edges[m]):
            # a package's __init__ importing its own submodules is not a circle of the rooms
            if t.startswith(m + "."):
                continue
            if state.get(t) == 1:
                circles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [])
    assert not circles, "import circles:\n" + "\n".join(" -> ".join(c) for c in circles)


def test_module_names_are_unique():
    names = {}
    for mod in modules():
        leaf = mod.rsplit(".", 1)[-1]
        if mod != "metareason_ros" and not os.path.isdir(os.path.join(ROOT, *mod.split("."))):
            names.setdefault(leaf, []).append(mod)
    same = {k: v for k, v in names.items() if len(v) > 1}
    assert not same, f"modules sharing a name: {same}"


def test_no_test_file_over_600_lines():
    here = os.path.dirname(os.path.abspath(__file__))
    long = {f: n for f in os.listdir(here) if f.endswith(".py")
            for n in [sum(1 for _ in open(os.path.join(here, f), encoding="utf-8"))] if n > 600}
    assert not long, f"test files over 600 lines (split them by feature): {long}"


def test_the_rules_catch_what_they_name(tmp_path):
    """The graph reader sees a function-level import and resolves a relative one."""
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from .x import y\n    import rclpy\n")
    known = {"metareason_ros.core.a", "metareason_ros.core.x", "metareason_ros.core.x.y"}
    assert imports_of(str(src), "metareason_ros.core.a", known) == {
        "metareason_ros.core.x", "metareason_ros.core.x.y", "rclpy"}


def test_the_yaml_states_the_defaults():
    with open(os.path.join(ROOT, "config", "metareason.yaml"), encoding="utf-8") as f:
        cfg = yaml.safe_load(f)
    planner = cfg["/**/planner_node"]["ros__parameters"]
    meta = cfg["/**/metareasoner_node"]["ros__parameters"]
    assert planner["planner"] == meta["planner"] == defaults.PLANNER
    assert planner["running_time"] == defaults.RUNNING_TIME
    assert planner["steps"] == defaults.STEPS
    assert planner["phase1_time"] == defaults.PHASE1_TIME
    assert planner["clock"] == defaults.CLOCK
    assert meta["w"] == defaults.W
