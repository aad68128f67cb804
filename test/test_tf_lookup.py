"""tf_lookup's planar chain maths, without ROS: yaw from quaternions, composition, and chain
lookups through the latest transforms (common ancestor, no age limit, the errors' wording).
The expected poses are worked out by hand in the comments, not with the module's own helpers."""
import math
import random

import pytest

from metareason_ros.nodes.tf_lookup import (Transform2D, TransformTree, TransformUnavailable,
                                            compose, invert, yaw_of)

HALF_PI = math.pi / 2


def quat(roll: float, pitch: float, yaw: float) -> tuple:
    """(x, y, z, w) of roll about x, then pitch about y, then yaw about z (ZYX)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def test_yaw_of_ignores_roll_and_pitch():
    assert yaw_of(0.0, 0.0, math.sin(0.35), math.cos(0.35)) == pytest.approx(0.7)
    assert yaw_of(0.0, 0.0, 0.0, 1.0) == 0.0
    assert yaw_of(0.0, 0.0, 1.0, 0.0) == pytest.approx(math.pi)
    for yaw in (-2.5, -0.4, 0.0, 1.2, 3.0):
        assert yaw_of(*quat(0.2, -0.15, yaw)) == pytest.approx(yaw, abs=1e-12)


def test_compose_and_invert():
    # base_link at (1, 2) facing +y; a point 3 m ahead of it is at (1, 5) facing +y
    x, y, yaw = compose((1.0, 2.0, HALF_PI), (3.0, 0.0, 0.0))
    assert (x, y, yaw) == pytest.approx((1.0, 5.0, HALF_PI))
    # yaw wraps into (-pi, pi]
    assert compose((0.0, 0.0, 3.0), (0.0, 0.0, 1.0))[2] == pytest.approx(4.0 - 2 * math.pi)
    rng = random.Random(3)
    for _ in range(50):
        a = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3))
        b = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3))
        c = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3))
        assert compose(a, invert(a)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
        assert compose(invert(a), a) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
        assert compose(compose(a, b), c) == pytest.approx(compose(a, compose(b, c)), abs=1e-9)


def _tree(stamp: float = 10.0) -> TransformTree:
    tree = TransformTree()
    tree.set(Transform2D("map", "odom", (1.0, 2.0, HALF_PI), 0.0, static=True))
    tree.set(Transform2D("odom", "base_link", (3.0, 0.0, 0.0), stamp, static=False))
    tree.set(Transform2D("odom", "laser", (3.0, 1.0, 0.0), stamp, static=False))
    return tree


def test_lookup_composes_the_chain_through_the_common_ancestor():
    tree = _tree()
    # robot 3 m along odom's x, odom rotated +90 deg at (1, 2) in map: robot at (1, 5), +90 deg
    assert tree.lookup("map", "base_link") == pytest.approx((1.0, 5.0, HALF_PI))
    # the other way round: map's origin is 5 m behind the robot and 1 m to its left
    assert tree.lookup("base_link", "map") == pytest.approx((-5.0, 1.0, -HALF_PI))
    # siblings under odom: the laser 1 m to the robot's left, never through map
    assert tree.lookup("base_link", "laser") == pytest.approx((0.0, 1.0, 0.0))
    # leading slashes are dropped as tf2 does, and a frame in itself is the identity
    assert tree.lookup("/map", "/base_link") == pytest.approx((1.0, 5.0, HALF_PI))
    assert tree.lookup("odom", "odom") == (0.0, 0.0, 0.0)
    # the latest transform of a child replaces the earlier one
    tree.set(Transform2D("odom", "base_link", (4.0, 0.0, 0.0), 11.0, static=False))
    assert tree.lookup("map", "base_link") == pytest.approx((1.0, 6.0, HALF_PI))


def test_the_latest_transform_is_used_whatever_its_age():
    """As tf2 at time 0 (Nav2's getCurrentPose): no age limit, static or dynamic."""
    tree = _tree(stamp=10.0)
    assert tree.lookup("map", "base_link") == pytest.approx((1.0, 5.0, HALF_PI))
    tree.set(Transform2D("odom", "base_link", (4.0, 0.0, 0.0), 9.0, static=False))
    # a later message with an older stamp still replaces it: the latest received
    assert tree.lookup("map", "base_link") == pytest.approx((1.0, 6.0, HALF_PI))


def test_errors_name_both_frames_and_why():
    tree = _tree()
    with pytest.raises(TransformUnavailable) as err:
        tree.lookup("map", "base_footprint")
    assert str(err.value) == (
        "no transform from 'base_footprint' to 'map': frame 'base_footprint' unknown (frames "
        "seen on /tf and /tf_static: base_link, laser, map, odom)")
    empty = TransformTree()
    with pytest.raises(TransformUnavailable, match=r"frame 'base_link' and 'map' unknown .*"
                                                   r"none yet\)"):
        empty.lookup("map", "base_link")
    tree.set(Transform2D("world", "gps", (0.0, 0.0, 0.0), 10.0, static=True))
    with pytest.raises(TransformUnavailable) as err:
        tree.lookup("gps", "base_link")
    assert str(err.value) == ("no transform from 'base_link' to 'gps': they are in different "
                              "frame trees (roots 'map' and 'world')")
    loop = TransformTree()
    loop.set(Transform2D("a", "b", (1.0, 0.0, 0.0), 0.0, static=True))
    loop.set(Transform2D("b", "a", (1.0, 0.0, 0.0), 0.0, static=True))
    with pytest.raises(TransformUnavailable, match="loop"):
        loop.lookup("a", "b")


def test_malformed_transforms_are_ignored_as_tf2_does():
    tree = TransformTree()
    tree.set(Transform2D("", "base_link", (1.0, 0.0, 0.0), 0.0, static=True))
    tree.set(Transform2D("odom", "odom", (1.0, 0.0, 0.0), 0.0, static=True))
    assert tree.frames() == set()
