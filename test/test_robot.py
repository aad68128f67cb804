import math

import numpy as np
import pytest

from metareason_ros.core.world.robot import FootprintError, Robot


def test_l_shape_is_valid_and_sized_for_500m():
    r = Robot.l_shape()
    assert 30 < r.circumscribed_radius < 45
    assert math.isclose(r.inscribed_radius, 6.0)


def test_clockwise_polygon_is_reoriented():
    cw = [(0, 0), (0, 1), (1, 1), (1, 0)]
    r = Robot(cw)
    x, y = r.footprint[:, 0], r.footprint[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0


@pytest.mark.parametrize("pts, msg", [
    ([(0, 0), (1, 1)], "at least 3"),
    ([(0, 0), (1, 0), (2, 0)], "zero area"),
    ([(0, 0), (2, 2), (2, 0), (0, 1)], "cross"),
    ([(0, 0), (1, float("nan")), (1, 0)], "finite"),
])
def test_bad_footprints(pts, msg):
    with pytest.raises(FootprintError, match=msg):
        Robot(pts)


def test_transform():
    r = Robot([(0, 0), (2, 0), (2, 1), (0, 1)])
    p = r.transformed(10, 5, math.pi / 2)
    assert np.allclose(p[1], (10, 7))
