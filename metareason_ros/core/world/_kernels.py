"""Compiled (numba) collision kernels: the planner's hot paths.

Module-level functions so that numba's on-disk cache (``cache=True``) works: a process loads
them in milliseconds instead of compiling for seconds. Semantics are documented in collision.py.
"""
import math

import numba
import numpy as np

jit = numba.njit(cache=True, nogil=True)
EPS = 1e-7  # a touch wider than the reference's margin: never free where it collides


@jit
def square_meets_polygon(cx, cy, half, pu, pv, margin):
    # Exact for margin 0; for margin > 0 a superset of "within margin of the polygon".
    n = pu.shape[0]
    inside = False
    h = half + margin + EPS
    for i in range(n):
        ax, ay = pu[i], pv[i]
        j = i + 1 if i + 1 < n else 0
        bx, by = pu[j], pv[j]
        if (ay > cy) != (by > cy):
            if cx < ax + (cy - ay) * (bx - ax) / (by - ay):
                inside = not inside
        if (min(ax, bx) <= cx + h and max(ax, bx) >= cx - h
                and min(ay, by) <= cy + h and max(ay, by) >= cy - h):
            nx, ny = by - ay, ax - bx
            reach = (half + EPS) * (abs(nx) + abs(ny)) + margin * math.sqrt(nx * nx + ny * ny)
            if abs(nx * (cx - ax) + ny * (cy - ay)) <= reach + EPS:
                return True
    return inside


@jit
def exact_free(occ, fp, ox, oy, inv_res, margin, x, y, yaw):
    h, w = occ.shape
    n = fp.shape[0]
    c, s = math.cos(yaw), math.sin(yaw)
    pu = np.empty(n)
    pv = np.empty(n)
    for i in range(n):
        pu[i] = (x + c * fp[i, 0] - s * fp[i, 1] - ox) * inv_res
        pv[i] = (y + s * fp[i, 0] + c * fp[i, 1] - oy) * inv_res
    c0 = int(math.floor(pu.min() - margin - EPS))
    c1 = int(math.floor(pu.max() + margin + EPS))
    r0 = int(math.floor(pv.min() - margin - EPS))
    r1 = int(math.floor(pv.max() + margin + EPS))
    if c0 < 0 or r0 < 0 or c1 >= w or r1 >= h:
        return False  # touches the outside of the map
    for r in range(r0, r1 + 1):
        for cc in range(c0, c1 + 1):
            if occ[r, cc] and square_meets_polygon(cc + 0.5, r + 0.5, 0.5, pu, pv, margin):
                return False
    return True


# The C-space map as the kernels see it, a tuple ``cmap`` (see collision.CSpaceMap):
#   (cube, cells, pref, optr, ody, ox0, ox1, iptr, idy, ix0, ix1, R)
# cube: uint8 (n_yaw, h, w) classes, or (n_yaw, 0, 0) in band mode, where instead
# cells: uint8 (h, w), FREE or BLOCKED at every yaw, or BAND (classes computed per query);
# pref: row prefix sums of the occupancy grid padded by R occupied cells on every side;
# optr/iptr + (dy, x0, x1): the row runs of each yaw bin's outer and inner mask.
BAND = 3


@jit
def cmap_n_yaw(cmap):
    return cmap[3].shape[0] - 1


@jit
def _runs_hit(pref, rr, cc, ptr, dys, x0s, x1s, b):
    for j in range(ptr[b], ptr[b + 1]):
        r = rr + dys[j]
        if np.int64(pref[r, cc + x1s[j] + 1]) - np.int64(pref[r, cc + x0s[j]]) > 0:
            return True
    return False


@jit
def state_class(cmap, b, row, col):
    """FREE (0), UNCERTAIN (1) or BLOCKED (2) of yaw bin b at an in-map cell: the cube's entry,
    or in band mode the same value from the masks' row runs (an occupied-cell count each)."""
    cube = cmap[0]
    if cube.shape[1] > 0:
        return cube[b, row, col]
    k = cmap[1][row, col]
    if k != BAND:
        return k
    pref = cmap[2]
    R = cmap[11]
    if _runs_hit(pref, row + R, col + R, cmap[7], cmap[8], cmap[9], cmap[10], b):
        return 2
    if _runs_hit(pref, row + R, col + R, cmap[3], cmap[4], cmap[5], cmap[6], b):
        return 1
    return 0


@jit
def state_free(cmap, occ, fp, ox, oy, inv_res, margin, x, y, yaw):
    n_yaw = cmap_n_yaw(cmap)
    h, w = occ.shape
    u = (x - ox) * inv_res
    v = (y - oy) * inv_res
    if u < 0.0 or v < 0.0 or u >= w or v >= h:
        return False
    b = int(math.floor((yaw + math.pi) * (n_yaw / (2.0 * math.pi)))) % n_yaw
    k = state_class(cmap, b, int(v), int(u))
    if k == 0:
        return True
    if k == 2:
        return False
    return exact_free(occ, fp, ox, oy, inv_res, margin, x, y, yaw)


@jit
def states_free(cmap, occ, fp, ox, oy, inv_res, margin, xs, ys, yaws):
    out = np.empty(xs.shape[0], dtype=np.bool_)
    for i in range(xs.shape[0]):
        out[i] = state_free(cmap, occ, fp, ox, oy, inv_res, margin, xs[i], ys[i], yaws[i])
    return out


@jit
def n_substeps(dx, dy, dt, radius, step):
    # Every footprint point moves at most |d(xy)| + radius |d(yaw)| along a segment.
    return max(int(math.ceil((math.sqrt(dx * dx + dy * dy) + radius * abs(dt)) / step)), 1)


@jit
def wrap_delta(dt):
    if dt > math.pi:
        return dt - 2.0 * math.pi
    if dt < -math.pi:
        return dt + 2.0 * math.pi
    return dt


@jit
def motion_free(cmap, occ, fp, ox, oy, inv_res, margin, radius, step,
                x1, y1, t1, x2, y2, t2):
    """+n if the n checked states are all free, -k if the k-th checked one is not."""
    dx = x2 - x1
    dy = y2 - y1
    dt = wrap_delta(t2 - t1)
    n = n_substeps(dx, dy, dt, radius, step)
    # End state first, then the interior coarse to fine (odd multiples of each power of
    # two): a motion through an obstacle fails after a few checks instead of a sweep.
    stride = 1
    while stride * 2 < n:
        stride *= 2
    i = n
    checked = 0
    while True:
        checked += 1
        f = i / n
        t = t1 + f * dt
        if t >= math.pi:
            t -= 2.0 * math.pi
        elif t < -math.pi:
            t += 2.0 * math.pi
        if not state_free(cmap, occ, fp, ox, oy, inv_res, margin,
                          x1 + f * dx, y1 + f * dy, t):
            return -checked
        if i == n:
            i = stride
        else:
            i += 2 * stride
        while i >= n:
            stride //= 2
            if stride == 0:
                return n
            i = stride
    return n


@jit
def path_exact_free(occ, fp, ox, oy, inv_res, radius, poses, step):
    if poses.shape[0] == 1:
        return exact_free(occ, fp, ox, oy, inv_res, 0.0, poses[0, 0], poses[0, 1],
                          poses[0, 2])
    for k in range(poses.shape[0] - 1):
        x1, y1, t1 = poses[k, 0], poses[k, 1], poses[k, 2]
        dx = poses[k + 1, 0] - x1
        dy = poses[k + 1, 1] - y1
        dt = wrap_delta(poses[k + 1, 2] - t1)
        n = n_substeps(dx, dy, dt, radius, step)
        for i in range(n + 1):
            f = i / n
            if not exact_free(occ, fp, ox, oy, inv_res, 0.0, x1 + f * dx, y1 + f * dy,
                              t1 + f * dt):
                return False
    return True


@jit
def yaw_bin_masks(fp, n_yaw, sub_angles, half_out, chord, radius):
    """Outer and inner masks per yaw bin (see collision.yaw_bin_masks); fp in cell units."""
    k = 2 * radius + 1
    outer = np.zeros((n_yaw, k, k), dtype=np.bool_)
    inner = np.ones((n_yaw, k, k), dtype=np.bool_)
    n = fp.shape[0]
    pu = np.empty(n)
    pv = np.empty(n)
    bin_width = 2.0 * math.pi / n_yaw
    half_gap = bin_width / (2 * sub_angles)
    for b in range(n_yaw):
        for s in range(sub_angles):
            yaw = -math.pi + b * bin_width + (2 * s + 1) * half_gap
            c, sn = math.cos(yaw), math.sin(yaw)
            for i in range(n):
                pu[i] = c * fp[i, 0] - sn * fp[i, 1]
                pv[i] = sn * fp[i, 0] + c * fp[i, 1]
            for r in range(k):
                oy = float(r - radius)
                for q in range(k):
                    ox = float(q - radius)
                    if not outer[b, r, q] and square_meets_polygon(ox, oy, half_out, pu, pv,
                                                                   0.0):
                        outer[b, r, q] = True
                    if inner[b, r, q]:
                        inner[b, r, q] = _inside_by(ox, oy, pu, pv, chord)
    return outer, inner


@jit
def _inside_by(x, y, pu, pv, margin):
    """Is (x, y) inside the polygon and further than ``margin`` from its boundary?"""
    n = pu.shape[0]
    inside = False
    best = 1e300
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        ax, ay, bx, by = pu[i], pv[i], pu[j], pv[j]
        if (ay > y) != (by > y):
            if x < ax + (y - ay) * (bx - ax) / (by - ay):
                inside = not inside
        dx, dy = bx - ax, by - ay
        t = ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)
        t = min(1.0, max(0.0, t))
        ex, ey = ax + t * dx - x, ay + t * dy - y
        best = min(best, ex * ex + ey * ey)
    return inside and math.sqrt(best) > margin + EPS
