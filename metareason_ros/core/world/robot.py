"""Rigid planar robots: a simple polygon footprint moving in SE(2) = (x, y, yaw)."""
from __future__ import annotations

import math
from dataclasses import dataclass
import json

import numpy as np


class FootprintError(ValueError):
    """The footprint is not a usable simple polygon; the message says why."""


# The paper's L-shaped robot, sized for its 500 x 500 m workspaces (metres, robot frame).
# Arms of 40 m and 28 m, 12 m thick; the reference point sits inside the corner block.
L_SHAPE = ((-6.0, -6.0), (34.0, -6.0), (34.0, 6.0), (6.0, 6.0), (6.0, 22.0), (-6.0, 22.0))


@dataclass(frozen=True)
class Robot:
    """A footprint polygon (counter-clockwise, metres) about the robot's reference point."""

    footprint: np.ndarray

    def __post_init__(self):
        pts = np.asarray(self.footprint, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
            raise FootprintError(
                f"footprint: need at least 3 (x, y) vertices, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise FootprintError("footprint: vertices must be finite numbers")
        area = _signed_area(pts)
        if abs(area) < 1e-12:
            raise FootprintError("footprint: polygon has zero area")
        if area < 0:
            pts = pts[::-1].copy()
        if not _is_simple(pts):
            raise FootprintError("footprint: edges cross each other; give a simple polygon")

        pts.setflags(write=False)
        object.__setattr__(self, "footprint", pts)

    @classmethod
    def from_flat(cls, values, field: str = "footprint") -> "Robot":
        """A robot from a flat [x0, y0, x1, y1, ...] list (the ROS parameter's and the command
        line's form); FootprintError names ``field`` and says what is wrong."""
        try:
            flat = [float(v) for v in values]
        except (TypeError, ValueError) as exc:
            raise FootprintError(f"{field}: expected numbers [x0, y0, x1, y1, ...] in metres, "
                                 f"got {values!r}") from exc
        if len(flat) < 6 or len(flat) % 2:
            raise FootprintError(f"{field}: need a flat list of at least 3 (x, y) vertices "
                                 f"(an even count of at least 6 numbers), got {len(flat)}")
        try:
            robot = cls(np.asarray(flat).reshape(-1, 2))
        except FootprintError as exc:
            raise FootprintError(f"{field}: {str(exc).removeprefix('footprint: ')}") from exc
        if robot.inscribed_radius <= 1e-9:
            # the normalisers' disc is the largest one about the reference point
            raise FootprintError(f"{field}: the reference point (0, 0) must lie inside the "
                                 "polygon, not on or outside an edge: give the vertices in the "
                                 "robot frame about a point inside the base")
        return robot

    @classmethod
    def from_nav2(cls, text: str, field: str = "footprint") -> "Robot":
        """A robot from Nav2's footprint string ``"[[x0, y0], [x1, y1], ...]"`` (metres, robot
        frame), as nav2_costmap_2d reads its ``footprint`` parameter."""
        try:
            pts = json.loads(text)
            flat = [float(v) for xy in pts for v in _pair(xy)]
        except (TypeError, ValueError) as exc:
            raise FootprintError(f"{field}: expected Nav2's form \"[[x0, y0], [x1, y1], ...]\" "
                                 f"(at least 3 points, metres), got {text!r}") from exc
        return cls.from_flat(flat, field)

    @classmethod
    def circle(cls, radius: float, field: str = "robot_radius", sides: int = 16) -> "Robot":
        """A round robot of ``radius`` metres as the regular polygon that circumscribes the disc
        (so a check of the polygon never passes where the disc would collide)."""
        r = float(radius)
        if not (math.isfinite(r) and r > 0):
            raise FootprintError(f"{field}: must be a finite number > 0 (m), got {radius!r}")
        a = np.arange(sides) * 2 * math.pi / sides
        R = r / math.cos(math.pi / sides)
        return cls(np.column_stack((R * np.cos(a), R * np.sin(a))))

    def padded(self, padding: float, field: str = "footprint_padding") -> "Robot":
        """The footprint grown by ``padding`` metres (each edge moved outwards, mitred corners),
        as Nav2's footprint_padding; 0 returns the robot itself."""
        d = float(padding)
        if not (math.isfinite(d) and d >= 0):
            raise FootprintError(f"{field}: must be a finite number >= 0 (m), got {padding!r}")
        if d == 0:
            return self
        p = self.footprint  # counter-clockwise: the outward normal of edge (a, b) is (dy, -dx)
        e = np.roll(p, -1, axis=0) - p
        n = np.column_stack((e[:, 1], -e[:, 0])) / np.hypot(e[:, 0], e[:, 1])[:, None]
        n_prev = np.roll(n, 1, axis=0)  # the edge ending at each vertex
        bis = n + n_prev
        cos_half = np.sum(bis * n, axis=1) / np.maximum(np.hypot(bis[:, 0], bis[:, 1]), 1e-12)
        offset = bis / np.maximum(np.hypot(bis[:, 0], bis[:, 1]), 1e-12)[:, None] * \
            (d / np.maximum(cos_half, 1e-6))[:, None]
        try:
            return Robot(p + offset)
        except FootprintError as exc:
            raise FootprintError(f"{field}: {d:g} m folds the footprint over itself; give a "
                                 "smaller padding") from exc

    def flat(self) -> list:
        """The footprint as [x0, y0, x1, y1, ...] (counter-clockwise)."""
        return [float(v) for v in self.footprint.ravel()]

    @classmethod
    def l_shape(cls, scale: float = 1.0) -> "Robot":
        return cls(np.asarray(L_SHAPE) * float(scale))

    @property
    def circumscribed_radius(self) -> float:
        """Largest distance from the reference point to the footprint."""
        return float(np.max(np.hypot(self.footprint[:, 0], self.footprint[:, 1])))

    @property
    def inscribed_radius(self) -> float:
        """Radius of the largest disc about the reference point inside the footprint (0 if outside)."""
        if not point_in_polygon(np.zeros((1, 2)), self.footprint)[0]:
            return 0.0
        return float(np.min(_point_segment_distance(np.zeros(2), self.footprint)))

    def transformed(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Footprint vertices in the world for pose (x, y, yaw)."""
        c, s = math.cos(yaw), math.sin(yaw)
        fp = self.footprint
        return np.column_stack((x + c * fp[:, 0] - s * fp[:, 1], y + s * fp[:, 0] + c * fp[:, 1]))


def _pair(xy):
    if len(xy) != 2:
        raise ValueError(f"a point has {len(xy)} coordinates")
    return xy


def robot_of(footprint) -> Robot:
    """The robot of a footprint as specs and manifests store it ([[x, y], ...]; None: the L
    shape, which is what data and models made before footprints were stored used)."""
    if footprint is None:
        return Robot.l_shape()
    return Robot(np.asarray(footprint, dtype=float).reshape(-1, 2))


def same_robot(a: Robot, b: Robot) -> bool:
    """Same footprint (to a micrometre), whatever the vertex order it was given in."""
    fa, fb = a.footprint, b.footprint
    if fa.shape != fb.shape:
        return False
    return any(np.allclose(np.roll(fa, k, axis=0), fb, atol=1e-6) for k in range(len(fa)))


def _signed_area(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _is_simple(pts: np.ndarray) -> bool:
    n = len(pts)
    edges = [(pts[i], pts[(i + 1) % n]) for i in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue  # neighbours share a vertex
            if _segments_intersect(*edges[i], *edges[j]):
                return False
    return True


def _segments_intersect(p1, p2, p3, p4) -> bool:
    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    d1, d2 = orient(p3, p4, p1), orient(p3, p4, p2)
    d3, d4 = orient(p1, p2, p3), orient(p1, p2, p4)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return True

    def on_seg(a, b, c):
        return (min(a[0], b[0]) <= c[0] <= max(a[0], b[0])
                and min(a[1], b[1]) <= c[1] <= max(a[1], b[1]))

    return ((d1 == 0 and on_seg(p3, p4, p1)) or (d2 == 0 and on_seg(p3, p4, p2))
            or (d3 == 0 and on_seg(p1, p2, p3)) or (d4 == 0 and on_seg(p1, p2, p4)))


def point_in_polygon(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule for many points at once; points (N, 2), poly (M, 2) -> bool (N,)."""
    px = points[:, 0][:, None]
    py = points[:, 1][:, None]
    x1, y1 = poly[:, 0][None, :], poly[:, 1][None, :]
    x2, y2 = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    crosses = (y1 > py) != (y2 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
    return np.count_nonzero(crosses & (px < xint), axis=1) % 2 == 1


def _point_segment_distance(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    closest = a + t[:, None] * ab
    return np.hypot(closest[:, 0] - p[0], closest[:, 1] - p[1])
