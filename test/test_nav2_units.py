"""Pure functions behind the Nav2 drop-in: dense paths, Nav2's footprint forms, error codes."""
import math

import numpy as np
import pytest

from metareason_ros.core.planning.paths import YAW_STEP, densify, max_gap, with_goal
from metareason_ros.core.world.robot import FootprintError, Robot, point_in_polygon
from metareason_ros.nodes.interfaces import NAV2_ERROR_CODES, nav2_error_code
from metareason_ros.nodes.map_input import robot_from_values

L_FLAT = [-6.0, -6.0, 34.0, -6.0, 34.0, 6.0, 6.0, 6.0, 6.0, 22.0, -6.0, 22.0]
BASE = {"footprint": L_FLAT, "robot_radius": 0.0, "footprint_padding": 0.0}


def test_densify_keeps_every_waypoint_and_bounds_steps():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.37, math.pi / 2],
                      [1.0, 0.37, -3.0]])
    out = densify(poses, 0.05)
    assert max_gap(out) <= 0.05 + 1e-12
    yaw_steps = np.abs(np.remainder(np.diff(out[:, 2]) + np.pi, 2 * np.pi) - np.pi)
    assert yaw_steps.max() <= YAW_STEP + 1e-12
    for p in poses:  # every input pose, in order
        assert np.any(np.all(np.isclose(out, p), axis=1))
    assert np.allclose(out[0], poses[0]) and np.allclose(out[-1], poses[-1])
    # the turn from pi/2 to -3.0 goes the short way round (through pi), not back through 0
    last = out[np.isclose(out[:, 1], 0.37)]
    assert np.all((last[:, 2] >= math.pi / 2 - 1e-9) | (last[:, 2] <= -3.0 + 1e-9))
    with pytest.raises(ValueError, match="path_resolution"):
        densify(poses, 0.0)


def test_with_goal_ends_exactly_at_the_goal_once():
    poses = np.array([[0.0, 0.0, 0.0], [0.9, 0.0, 0.1]])
    out = with_goal(poses, (1.0, 0.0, 0.0))
    assert out.shape == (3, 3) and np.array_equal(out[-1], [1.0, 0.0, 0.0])
    assert with_goal(out, (1.0, 0.0, 0.0)).shape == (3, 3)  # already there: not twice


def test_nav2_footprint_string_radius_and_padding():
    box = Robot.from_nav2("[[0.25, 0.2], [0.25, -0.2], [-0.25, -0.2], [-0.25, 0.2]]")
    assert box.inscribed_radius == pytest.approx(0.2)
    grown = box.padded(0.01)
    assert np.abs(grown.footprint).max(axis=0) == pytest.approx([0.26, 0.21])
    round_ = Robot.circle(0.3)
    assert round_.inscribed_radius == pytest.approx(0.3)  # the polygon contains the disc
    ang = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    disc = np.column_stack((0.2999 * np.cos(ang), 0.2999 * np.sin(ang)))
    assert point_in_polygon(disc, round_.footprint).all()
    # the L's inner corner moves outwards too (a mitred offset of a non-convex polygon)
    assert any(np.allclose(v, (7.0, 7.0)) for v in Robot.l_shape().padded(1.0).footprint)
    for text, field in (("[[1, 2], [3]]", "footprint"), ("not json", "footprint")):
        with pytest.raises(FootprintError, match=field):
            Robot.from_nav2(text)
    with pytest.raises(FootprintError, match="footprint_padding"):
        box.padded(-1)


def test_the_robot_parameters_of_both_nodes():
    assert robot_from_values(BASE).flat() == L_FLAT
    assert robot_from_values({**BASE, "footprint": "[]", "robot_radius": 0.3}) \
        .inscribed_radius == pytest.approx(0.3)
    # the default footprint with a radius: the radius (nobody gave the L shape on purpose)
    assert robot_from_values({**BASE, "robot_radius": 0.3}).inscribed_radius == \
        pytest.approx(0.3)
    nav2 = {**BASE, "footprint": "[[0.25, 0.2], [0.25, -0.2], [-0.25, -0.2], [-0.25, 0.2]]",
            "footprint_padding": 0.05}
    assert robot_from_values(nav2).inscribed_radius == pytest.approx(0.25)
    with pytest.raises(FootprintError, match="not both"):
        robot_from_values({**nav2, "robot_radius": 0.2})
    with pytest.raises(FootprintError, match="footprint: empty"):
        robot_from_values({**BASE, "footprint": "[]"})


def test_error_codes_are_nav2s():
    assert nav2_error_code("NONE") == 0
    assert [nav2_error_code(c) for c in ("START_OUTSIDE_MAP", "GOAL_OUTSIDE_MAP",
                                         "START_OCCUPIED", "GOAL_OCCUPIED", "TIMEOUT",
                                         "NO_VALID_PATH")] == list(range(203, 209))
    assert nav2_error_code("WRONG_FRAME") == NAV2_ERROR_CODES["TF_ERROR"] == 202
    assert nav2_error_code("INVALID_PLANNER_PARAM") == 201
    for ours in ("NO_MAP", "BUSY", "PLANNER_CRASHED", "INACTIVE", "CANCELED"):
        assert nav2_error_code(ours) == 200



def test_nav2_planner_ids_resolve_as_nav2s_planner_server():
    from metareason_ros.core.planning.planner import PlanningError
    from metareason_ros.core.planning.planner import ANYTIME_PLANNERS
    from metareason_ros.nodes.planner_config import (PARAMETERS, nav2_plugin_warnings,
                                                     resolve_planner, validate)

    base = {k: (v[0] if not hasattr(v[0], "name") else None) for k, v in PARAMETERS.items()}
    assert resolve_planner(base, "")[0] == "GridBased"  # one id: an empty one selects it
    assert resolve_planner(base, "GridBased")[1].name == "RRTstar"  # the planner parameter
    two = {**base, "planner_plugins": ["GridBased", "Fast"], "Fast.plugin": "InformedRRTstar",
           "Fast.planner_params": "range=3"}
    assert validate(two) is None
    pid, spec = resolve_planner(two, "Fast")
    assert (pid, spec.name, spec.params) == ("Fast", "InformedRRTstar", {"range": "3"})
    for planner_id, text in (("", "name one"), ("Bogus", "'Bogus' is not one of")):
        with pytest.raises(PlanningError) as err:
            resolve_planner(two, planner_id)
        assert err.value.code == "INVALID_PLANNER" and text in err.value.message
        assert "INVALID_PLANNER" not in err.value.message  # the code is said once, by the caller
    # a Nav2 plugin class (the stock params') is accepted: the planner parameter runs instead
    nav2 = {**two, "Fast.plugin": "nav2_navfn_planner::NavfnPlanner"}
    assert validate(nav2) is None
    pid, spec = resolve_planner(nav2, "Fast")
    assert (pid, spec.name) == ("Fast", "RRTstar")
    assert nav2_plugin_warnings(nav2) == [
        "Fast.plugin: 'nav2_navfn_planner::NavfnPlanner' is a Nav2 planner plugin; planner id "
        "'Fast' runs the OMPL planner RRTstar (the planner parameter) instead. Set Fast.plugin "
        "to one of " + ", ".join(ANYTIME_PLANNERS) + " to choose another"]
    assert validate({**two, "Fast.plugin": "nav2/Bad/x"}) is None  # the older 'pkg/Class' form
    assert "Fast.plugin" in validate({**two, "Fast.plugin": "NotAPlanner"})
    assert "Fast.planner_params" in validate({**two, "Fast.planner_params": "nope=1"})
    assert "planner_plugins" in validate({**base, "planner_plugins": ["a.b"]})
    assert "global_frame" in validate({**base, "global_frame": "odom"})


def test_result_codes_come_from_the_result_types_constants():
    from metareason_ros.nodes import interfaces
    from metareason_ros.nodes.planner_nav2 import result_code

    to_pose, _ = interfaces.compute_path_to_pose()
    through = getattr(interfaces, "compute_path_through_poses", lambda: (None, None))()[0]
    if to_pose is None or through is None:
        pytest.skip("metareason_msgs not built")
    assert result_code(to_pose.Result, "GOAL_OCCUPIED") == 206
    assert result_code(to_pose.Result, "WRONG_FRAME") == 202
    assert result_code(through.Result, "GOAL_OCCUPIED") == 306
    assert result_code(through.Result, "NO_VIAPOINTS_GIVEN") == 309
    assert result_code(through.Result, "BUSY") == 300 and result_code(through.Result, "NONE") == 0


def test_costmap_values_and_the_lethal_only_workspace():
    from metareason_ros.core.world.workspace import Workspace
    from metareason_ros.nodes import conversions as conv
    from metareason_ros.testing.nav2_costmap import costmap_msg, inflated_costs, translate

    assert translate(np.array([0, 1, 128, 252, 253, 254, 255])).tolist() == \
        [0, 1, 50, 98, 99, 100, -1]
    occ = np.zeros((60, 80), dtype=bool)
    occ[30, 40] = True
    cost = inflated_costs(occ, 0.05, 0.2, 0.55)
    d = np.hypot(*np.meshgrid(np.arange(80) - 40, np.arange(60) - 30)) * 0.05
    assert cost[30, 40] == 254 and np.all(cost[(d <= 0.2) & ~occ] == 253)
    band = (d > 0.2) & (d <= 0.55)
    assert np.all((cost[band] > 0) & (cost[band] < 253)) and np.all(cost[d > 0.55] == 0)
    ws = Workspace(occ, 0.05, 1.0, 2.0)
    msg = costmap_msg(ws, 0.2, 0.55)
    values = np.frombuffer(bytes(msg.data), dtype=np.int8)
    assert set(np.unique(values)) >= {0, 99, 100} and ((values > 0) & (values < 99)).any()
    back = conv.costmap_to_workspace(msg)
    assert np.array_equal(back.occupied, occ) and (back.origin_x, back.origin_y) == (1.0, 2.0)
    # the same message read as an occupancy map: the inflation band becomes obstacle
    assert conv.occupancy_grid_to_workspace(msg).occupied.sum() > occ.sum()
    grid = values.copy()
    grid[0] = -1
    msg.data = grid.tobytes()
    assert not conv.costmap_to_workspace(msg, allow_unknown=True).occupied.ravel()[0]
    assert conv.costmap_to_workspace(msg, allow_unknown=False).occupied.ravel()[0]


def test_map_kind_is_checked():
    from metareason_ros.nodes.map_input import MAP_PARAMETERS, validate_map_values

    base = {k: v[0] for k, v in MAP_PARAMETERS.items()}
    assert validate_map_values(base) is None
    assert validate_map_values({**base, "map_kind": "costmap"}) is None
    assert "map_kind" in validate_map_values({**base, "map_kind": "lidar"})


def test_a_footprint_that_cannot_fit_the_map_is_said_with_its_parameters():
    from metareason_ros.core.world.workspace import Workspace
    from metareason_ros.nodes.planner_config import describe_robot, footprint_fit_warning

    ws = Workspace(np.zeros((160, 240), dtype=bool), 0.05)  # 12 x 8 m
    text = footprint_fit_warning(Robot.l_shape(), ws, BASE)
    assert "cannot fit" in text and "footprint" in text and "robot_radius" in text
    assert f"{Robot.l_shape().circumscribed_radius:.3g} m" in text
    box = Robot.from_nav2("[[0.25, 0.2], [0.25, -0.2], [-0.25, -0.2], [-0.25, 0.2]]")
    assert footprint_fit_warning(box, ws, BASE) == ""
    assert "[-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2], [0.25, 0.2]]" in describe_robot(box)
    assert "16-gon" in describe_robot(Robot.circle(0.3))
