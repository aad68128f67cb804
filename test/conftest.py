"""Shared fixtures. Every test process that creates a ROS context must set
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and its own ROS_DOMAIN_ID; this file sets both for the
whole test run (a domain id derived from the process id) so nothing leaves the machine."""
import atexit
import os
import re
import shutil
import tempfile

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
# the offline tools' on-disk caches (footprint routes): one of the run's own, so that no result
# of a test depends on what an earlier run or the user's commands left in ~/.cache
os.environ["METAREASON_CACHE_DIR"] = tempfile.mkdtemp(prefix="metareason-cache-")
atexit.register(shutil.rmtree, os.environ["METAREASON_CACHE_DIR"], True)


@pytest.fixture(scope="session")
def two_passage_problem():
    from metareason_ros.offline.generation.distributions import two_passages

    return two_passages(0)


@pytest.fixture(scope="session")
def two_passage_context(two_passage_problem):
    from metareason_ros.core.planning.planner import PlanningContext

    return PlanningContext(two_passage_problem.workspace)


# ------------------------------------------------------------------ the node stacks
# test_nodes_*.py: the sample map, a stack shared by a module's tests, stacks of a test's own
# (the Stack class and the helpers are in _node_stack.py). Module scope: once per test file.
@pytest.fixture(scope="module")
def bundled():
    """The bundled sample map (1 m cells), its start and goal: the shared stack's map."""
    import yaml
    from metareason_ros.core.world.workspace import Workspace
    from metareason_ros.data import SAMPLE_MAP

    ws = Workspace.from_yaml(SAMPLE_MAP)
    with open(SAMPLE_MAP, encoding="utf-8") as f:
        meta = yaml.safe_load(f)
    return ws, tuple(meta["start"]), tuple(meta["goal"])


@pytest.fixture(scope="module")
def sample(bundled):
    """The sample map at 2 m cells (max-pooled: no wall gets thinner), same start and goal:
    the map of the tests' own stacks, whose collision structures build 8 times faster."""
    from metareason_ros.core.world.workspace import Workspace

    ws, start, goal = bundled
    occ = ws.occupied.reshape(ws.height // 2, 2, ws.width // 2, 2).any(axis=(1, 3))
    return Workspace(occ, 2.0 * ws.resolution, ws.origin_x, ws.origin_y), start, goal


@pytest.fixture(scope="module")
def shared_stack(bundled, tmp_path_factory):
    from _node_stack import Stack

    s = Stack(str(tmp_path_factory.mktemp("shared")), bundled[0])
    try:
        s.ready()
        yield s
    finally:
        s.close()


@pytest.fixture
def stack(shared_stack):
    """The shared stack, in the state every test of it expects, before and after."""
    s = shared_stack
    s.revive()
    assert s.idle(), "an episode of an earlier test is still running"
    s.reset_parameters()
    if s.mon._stop_pub is not None:
        s.mon.node.destroy_publisher(s.mon._stop_pub)
        s.mon._stop_pub = None
    yield s
    s.revive()
    assert s.idle(), "the test left an episode running"
    s.reset_parameters()


@pytest.fixture
def make_stack(sample, tmp_path):
    """make(**Stack kwargs, publish_map=True, ready=True): a stack of the test's own."""
    from _node_stack import Stack

    made = []

    def make(*, publish_map=True, ready=True, ws=None, **kw):
        s = Stack(str(tmp_path / f"stack{len(made)}"), sample[0] if ws is None else ws, **kw)
        made.append(s)
        if ready:
            s.ready(publish_map)
        return s

    yield make
    for s in made:
        s.close()


# ------------------------------------------------------------------ the `slow` marker
# `-m "not slow"` is the edit-test loop: at most 40% of the tests, under 2 minutes on the 2-core
# VM; CI runs every test. Slow are: whole modules that run real pipelines or processes (named
# here, or any module whose source starts processes), every test that uses a module- or
# session-scoped fixture (a setup shared because it is expensive), so that a new file of
# either kind is caught too, and the tests of otherwise quick modules that took more than
# 0.2 s (`pytest -m "not slow" --durations=0`, 2026-12-24).
SLOW_MODULES = frozenset({
    "test_nodes_planning", "test_nodes_parameters", "test_nodes_errors", "test_nodes_faults",
    "test_nodes_models", "test_nodes_shutdown", "test_nodes_demo", "test_nav2", "test_msgs",
    "test_reproduce", "test_walkthrough",
    "test_budget_study", "test_budgets", "test_generate", "test_relabel", "test_planning",
    "test_planning_worker", "test_profile_recording", "test_training", "test_cnn_normaliser",
    "test_optimum", "test_packaging", "test_cli_errors", "test_cspace_band",
})
STARTS_PROCESSES = re.compile(r"\b(subprocess|multiprocessing|Popen|ProcessPoolExecutor|"
                              r"harness|_procs|colcon)\b")
SLOW_TESTS = frozenset({
    "test_collision.py::test_fast_checker_is_conservative_and_tight",
    "test_collision.py::test_exact_check_is_the_answer_of_its_touched_cells",
    "test_collision.py::test_motion_check_rejects_a_wall_crossing_and_paths_verify",
    "test_normalisers.py::test_footprint_geodesic_fill_marches_each_new_problem_once_on_a_pool",
    "test_normalisers.py::test_footprint_geodesic_and_the_cnn_floor_on_the_sample_map",
    "test_normalisers.py::test_compiled_march_matches_scipy_edt_mask_and_is_exact_on_a_grid_line",
    "test_shipped_models.py::test_cnn_normaliser_loads_and_predicts_sensibly",
    "test_shipped_models.py::test_every_policy_loads_validates_and_decides",
    "test_shipped_models.py::test_cnn_held_out_accuracy_is_what_its_manifest_says",
    "test_shipped_models.py::test_the_budget_sets_learned_their_budget_and_decide",
    "test_policies.py::test_value_iteration_batched_matches_single_and_brute_force",
    "test_distributions.py::test_seed_fixes_the_problem_and_poses_are_free_and_connected",
    "test_nodes_units.py::test_planner_parameter_validation",
    "test_nodes_units.py::test_shipped_config_matches_the_nodes_parameters",
    "test_modelfiles.py::test_every_method_round_trips",
    "test_footprint.py::test_a_cnn_of_another_robot_is_refused_and_auto_falls_back",
    "test_stopping_analysis.py::test_components_match_the_generating_variances",
    "test_distributions.py::test_map_distribution_on_a_user_map",
    "test_normalisers.py::test_coarsened_march_agrees_with_the_full_grid_on_a_large_map",
    "test_normalisers.py::"
    "test_footprint_geodesic_is_a_relaxation_that_closes_gaps_the_footprint_cannot_pass",
    "test_policies.py::test_per_step_decisions_match_batched_stop_steps",
    "test_parallel.py::test_on_a_published_dataset_k1_is_its_runs_and_k2_never_worse",
    "test_model_gate.py::test_only_gate_removes_the_refused_files_and_their_rows",
    "test_stopping_analysis.py::test_the_learner_reads_a_telltale_that_fixed_time_cannot",
    "test_workspace.py::test_yaml_unknown_cells_and_negate",
})
_SOURCE_CACHE: dict = {}


def _starts_processes(path) -> bool:
    if path not in _SOURCE_CACHE:
        with open(path, encoding="utf-8") as f:
            _SOURCE_CACHE[path] = bool(STARTS_PROCESSES.search(f.read()))
    return _SOURCE_CACHE[path]


def _shares_a_setup(item) -> bool:
    """Whether the test uses a module- or session-scoped fixture: a setup shared because it is
    expensive (a trained model set, a dataset, a planning context)."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(d.scope in ("module", "session", "package")
               for name in info.names_closure for d in info.name2fixturedefs.get(name, ())
               if not name.startswith("_") and name not in ("tmp_path_factory",
                                                             "monkeypatch", "capsys"))


def is_slow(item) -> bool:
    """Whether a collected test belongs to the slow set (see above)."""
    path = str(item.path)
    module = os.path.splitext(os.path.basename(path))[0]
    name = f"{os.path.basename(path)}::{item.originalname}"
    return (module in SLOW_MODULES or name in SLOW_TESTS or _starts_processes(path)
            or _shares_a_setup(item) or item.get_closest_marker("slow") is not None)


def pytest_addoption(parser):
    parser.addoption("--reverse", action="store_true",
                     help="run the collected tests in reverse order (finds tests that pass only "
                          "after another one ran)")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if is_slow(item):
            item.add_marker(pytest.mark.slow)
    if config.getoption("--reverse"):
        items.reverse()


# ------------------------------------------------------------------ CI: no silent skips
# Under CI=true the Nav2 drop-in tests must run: a skip there (metareason_msgs not built) fails
# the run instead of hiding the missing build.
CI_MUST_RUN = frozenset({"test_nav2.py"})


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if (os.environ.get("CI", "").lower() == "true" and report.skipped
            and os.path.basename(str(item.path)) in CI_MUST_RUN):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = (f"{item.nodeid} skipped under CI=true ({reason}); CI must run it: "
                           "build metareason_msgs with `.venv/bin/python scripts/build_msgs.py`")
