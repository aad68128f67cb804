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

