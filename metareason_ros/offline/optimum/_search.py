"""Compiled (numba) search kernels of the reference optimum (see lattice.py).

The lattice is the C-space cube itself: a state is (yaw bin, row, col) at the centre of its cell
and of its yaw bin; moves are the 8 translations within a bin (cost: metres) and a rotation by
one bin in place (cost: 0.5 x the bin width, as OMPL's SE(2) distance weighs yaw). Every state
and every move is checked with the planner's own compiled checker (``_kernels``), so a lattice
path is a path the planner could return.
"""
import heapq
import math

import numba
import numpy as np

from metareason_ros.core.world._kernels import (cmap_n_yaw, exact_free, motion_free, state_class,
                                                wrap_delta)

jit = numba.njit(cache=True, nogil=True)
INF = math.inf
YAW_WEIGHT = 0.5  # OMPL's SE(2) distance: metres + 0.5 x |yaw difference|


@jit
def _valid(valid, cmap, occ, fp, ox, oy, inv_res, margin, res, n, w, hw, s):
    v = valid[s]
    if v >= 0:
        return v == 1
    b = s // hw
    rem = s - b * hw
    r = rem // w
    c = rem - r * w
    k = state_class(cmap, b, r, c)
    if k == 0:
        ok = True
    elif k == 2:
        ok = False
    else:
        yaw = -math.pi + (b + 0.5) * (2.0 * math.pi / n)
        ok = exact_free(occ, fp, ox, oy, inv_res, margin, ox + (c + 0.5) * res,
                        oy + (r + 0.5) * res, yaw)
    valid[s] = 1 if ok else 0
    return ok


@jit
def lattice_search(cmap, occ, fp, ox, oy, inv_res, margin, radius, step, h2d,
                   sx, sy, syaw, gx, gy, gyaw, tol, weight, max_expansions):
    """A* from the start pose to any lattice state within ``tol`` (SE(2) distance) of the goal;
    ``weight`` > 1 inflates the heuristic (weighted A*: at most that factor above the lattice's
    optimum, far fewer expansions: the heuristic ignores yaw, so plain A* expands nearly every
    yaw bin of every cell it reaches).

    Returns (cost, states, expansions): the path's cost from the start pose, the state indices
    (b * h * w + r * w + c) from the first lattice state to the goal state, and how many states
    were expanded; cost is inf and states empty when the lattice holds no path.
    """
    n = cmap_n_yaw(cmap)
    h, w = occ.shape
    hw = h * w
    res = 1.0 / inv_res
    bin_w = 2.0 * math.pi / n
    rot_cost = YAW_WEIGHT * bin_w
    diag = math.sqrt(2.0) * res
    g = np.full(n * hw, INF)
    parent = np.full(n * hw, -1, dtype=np.int64)
    valid = np.full(n * hw, -1, dtype=np.int8)
    closed = np.zeros(n * hw, dtype=np.uint8)
    heap = [(0.0, 0.0, 0)]  # (f, -g, state): among equal f, the deeper state first
    heap.pop()
    # Sources: lattice states around the start pose that the start can move to.
    b0 = int(math.floor((syaw + math.pi) / bin_w)) % n
    c0 = int(math.floor((sx - ox) * inv_res))
    r0 = int(math.floor((sy - oy) * inv_res))
    for db in range(-1, 2):
        b = (b0 + db) % n
        yaw = -math.pi + (b + 0.5) * bin_w
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                r = r0 + dr
                c = c0 + dc
                if r < 0 or c < 0 or r >= h or c >= w:
                    continue
                s = b * hw + r * w + c
                if not _valid(valid, cmap, occ, fp, ox, oy, inv_res, margin, res, n, w, hw, s):
                    continue
                x = ox + (c + 0.5) * res
                y = oy + (r + 0.5) * res
                if motion_free(cmap, occ, fp, ox, oy, inv_res, margin, radius, step,
                               sx, sy, syaw, x, y, yaw) <= 0:
                    continue
                d = math.hypot(x - sx, y - sy) + YAW_WEIGHT * abs(wrap_delta(yaw - syaw))
                if d < g[s] and h2d[r * w + c] < INF:
                    g[s] = d
                    heapq.heappush(heap, (d + weight * h2d[r * w + c], -d, s))
    expansions = 0
    goal_state = -1
    while len(heap) > 0 and expansions < max_expansions:
        f, _, s = heapq.heappop(heap)
        if closed[s]:
            continue
        closed[s] = 1
        expansions += 1
        b = s // hw
        rem = s - b * hw
        r = rem // w
        c = rem - r * w
        x = ox + (c + 0.5) * res
        y = oy + (r + 0.5) * res
        yaw = -math.pi + (b + 0.5) * bin_w
        if math.hypot(x - gx, y - gy) + YAW_WEIGHT * abs(wrap_delta(yaw - gyaw)) <= tol:
            goal_state = s
            break
        free_here = state_class(cmap, b, r, c) == 0
        gs = g[s]
        for m in range(10):
            if m < 8:
                dr = (-1, -1, -1, 0, 0, 1, 1, 1)[m]
                dc = (-1, 0, 1, -1, 1, -1, 0, 1)[m]
                rr = r + dr
                cc = c + dc
                if rr < 0 or cc < 0 or rr >= h or cc >= w:
                    continue
                bb = b
                cost = diag if dr != 0 and dc != 0 else res
            else:
                rr = r
                cc = c
                bb = (b + (1 if m == 8 else n - 1)) % n
                cost = rot_cost
                dr = 0
                dc = 0
            t = bb * hw + rr * w + cc
            if closed[t] or h2d[rr * w + cc] >= INF:
                continue
            ng = gs + cost
            if ng >= g[t]:
                continue
            if not _valid(valid, cmap, occ, fp, ox, oy, inv_res, margin, res, n, w, hw, t):
                continue
            # Within one bin a move between the centres of two FREE cells (and, for a diagonal
            # move, the two cells beside its corner), or a rotation between two FREE bins,
            # stays in FREE states: no check.
            skip = free_here and state_class(cmap, bb, rr, cc) == 0
            if skip and dr != 0 and dc != 0:
                skip = (state_class(cmap, b, r + dr, c) == 0
                        and state_class(cmap, b, r, c + dc) == 0)
            if not skip:
                tyaw = -math.pi + (bb + 0.5) * bin_w
                if motion_free(cmap, occ, fp, ox, oy, inv_res, margin, radius, step,
                               x, y, yaw, ox + (cc + 0.5) * res, oy + (rr + 0.5) * res,
                               tyaw) <= 0:
                    continue
            g[t] = ng
            parent[t] = s
            heapq.heappush(heap, (ng + weight * h2d[rr * w + cc], -ng, t))
    if goal_state < 0:
        return INF, np.zeros(0, dtype=np.int64), expansions
    k = 0
    s = goal_state
    while s >= 0:
        k += 1
        s = parent[s]
    states = np.empty(k, dtype=np.int64)
    s = goal_state
    for i in range(k - 1, -1, -1):
        states[i] = s
        s = parent[s]
    return g[goal_state], states, expansions


@jit
def string_pull(cmap, occ, fp, ox, oy, inv_res, margin, radius, step, poses):
    """Greedy shortcut: from each kept pose, jump to the farthest later pose the planner's
    motion check allows (the path is feasible pose to pose, so a jump of one always is)."""
    n = poses.shape[0]
    keep = np.empty(n, dtype=np.int64)
    k = 0
    i = 0
    keep[k] = 0
    k += 1
    while i < n - 1:
        j = n - 1
        while j > i + 1:
            if motion_free(cmap, occ, fp, ox, oy, inv_res, margin, radius, step,
                           poses[i, 0], poses[i, 1], poses[i, 2],
                           poses[j, 0], poses[j, 1], poses[j, 2]) > 0:
                break
            j -= 1
        keep[k] = j
        k += 1
        i = j
    return poses[keep[:k]]


@jit
def se2_length(poses):
    total = 0.0
    for i in range(poses.shape[0] - 1):
        total += math.hypot(poses[i + 1, 0] - poses[i, 0], poses[i + 1, 1] - poses[i, 1])
        total += YAW_WEIGHT * abs(wrap_delta(poses[i + 1, 2] - poses[i, 2]))
    return total


@jit
def _pose_at(poses, cum, s):
    """The pose at SE(2) arc length ``s`` along the path (linear within a segment)."""
    n = poses.shape[0]
    i = np.searchsorted(cum, s, side="right") - 1
    if i >= n - 1:
        i = n - 2
    if i < 0:
        i = 0
    seg = cum[i + 1] - cum[i]
    f = 0.0 if seg <= 0.0 else (s - cum[i]) / seg
    f = min(1.0, max(0.0, f))
    yaw = poses[i, 2] + f * wrap_delta(poses[i + 1, 2] - poses[i, 2])
    if yaw >= math.pi:
        yaw -= 2.0 * math.pi
    elif yaw < -math.pi:
        yaw += 2.0 * math.pi
    return i, poses[i, 0] + f * (poses[i + 1, 0] - poses[i, 0]), \
        poses[i, 1] + f * (poses[i + 1, 1] - poses[i, 1]), yaw


@jit
def _cumulative(poses):
    cum = np.zeros(poses.shape[0])
    for i in range(poses.shape[0] - 1):
        cum[i + 1] = cum[i] + math.hypot(poses[i + 1, 0] - poses[i, 0],
                                         poses[i + 1, 1] - poses[i, 1]) \
            + YAW_WEIGHT * abs(wrap_delta(poses[i + 1, 2] - poses[i, 2]))
    return cum


@jit
def _random_span(p):
    """Two random points along the path (SE(2) arc lengths a <= b) and the poses there:
    (cumulative lengths, a, b, i, x1, y1, yaw1, j, x2, y2, yaw2), i and j their segments."""
    cum = _cumulative(p)
    total = cum[p.shape[0] - 1]
    a = np.random.random() * total
    b = np.random.random() * total
    if a > b:
        a, b = b, a
    i, x1, y1, t1 = _pose_at(p, cum, a)
    j, x2, y2, t2 = _pose_at(p, cum, b)
    return cum, a, b, i, x1, y1, t1, j, x2, y2, t2


@jit
def shortcut(cmap, occ, fp, ox, oy, inv_res, margin, radius, step, poses, tries, seed):
    """Random shortcuts between two points anywhere along the path (not only its vertices),
    kept when the straight SE(2) motion is shorter and passes the planner's motion check.
    Seeded: the same path and seed give the same result."""
    np.random.seed(seed)
    p = poses.copy()
    for _ in range(tries):
        n = p.shape[0]
        if n < 2:
            break
        cum, a, b, i, x1, y1, t1, j, x2, y2, t2 = _random_span(p)
        if j <= i:
            continue  # both on one segment: it is straight already
        direct = math.hypot(x2 - x1, y2 - y1) + YAW_WEIGHT * abs(wrap_delta(t2 - t1))
        if direct >= (b - a) - 1e-9:
            continue
        if motion_free(cmap, occ, fp, ox, oy, inv_res, margin, radius, step,
                       x1, y1, t1, x2, y2, t2) <= 0:
            continue
        q = np.empty((i + 1 + 2 + (n - j - 1), 3))
        q[:i + 1] = p[:i + 1]
        q[i + 1, 0], q[i + 1, 1], q[i + 1, 2] = x1, y1, t1
        q[i + 2, 0], q[i + 2, 1], q[i + 2, 2] = x2, y2, t2
        q[i + 3:] = p[j + 1:]
        p = q
    return p


@jit
def partial_shortcut(cmap, occ, fp, ox, oy, inv_res, margin, radius, step, poses, tries, seed):
    """Shortcuts of one part of the pose at a time (as OMPL's partial shortcutting): between two
    points along the path, either x, y move on the straight line while each vertex between
    keeps its yaw (the robot still turns where it must, so the line can pass a corner the full
    SE(2) interpolation would clip), or the yaw turns evenly while x, y stay. Kept when shorter
    in SE(2) length and every piece passes the planner's motion check. Seeded."""
    np.random.seed(seed)
    p = poses.copy()
    for _ in range(tries):
        n = p.shape[0]
        if n < 3:
            break
        cum, a, b, i, x1, y1, t1, j, x2, y2, t2 = _random_span(p)
        if j <= i or b - a <= 0.0:
            continue
        m = j - i  # vertices i+1 .. j lie between the two points
        q = np.empty((m + 2, 3))
        q[0, 0], q[0, 1], q[0, 2] = x1, y1, t1
        q[m + 1, 0], q[m + 1, 1], q[m + 1, 2] = x2, y2, t2
        xy_mode = np.random.random() < 0.5
        turn = wrap_delta(t2 - t1)
        for k in range(1, m + 1):
            f = (cum[i + k] - a) / (b - a)
            if xy_mode:
                q[k, 0] = x1 + f * (x2 - x1)
                q[k, 1] = y1 + f * (y2 - y1)
                q[k, 2] = p[i + k, 2]
            else:
                q[k, 0] = p[i + k, 0]
                q[k, 1] = p[i + k, 1]
                yaw = t1 + f * turn
                if yaw >= math.pi:
                    yaw -= 2.0 * math.pi
                elif yaw < -math.pi:
                    yaw += 2.0 * math.pi
                q[k, 2] = yaw
        if se2_length(q) >= (b - a) - 1e-9:
            continue
        ok = True
        for k in range(m + 1):
            if motion_free(cmap, occ, fp, ox, oy, inv_res, margin, radius, step,
                           q[k, 0], q[k, 1], q[k, 2], q[k + 1, 0], q[k + 1, 1],
                           q[k + 1, 2]) <= 0:
                ok = False
                break
        if not ok:
            continue
        r = np.empty((i + 1 + (m + 2) + (n - j - 1), 3))
        r[:i + 1] = p[:i + 1]
        r[i + 1:i + 3 + m] = q
        r[i + 3 + m:] = p[j + 1:]
        p = r
    return p


@jit
def perturb(cmap, occ, fp, ox, oy, inv_res, margin, radius, step, poses, tries, seed, sigma):
    """Moves of single interior vertices (x, y and yaw by a Gaussian of ``sigma`` metres, and
    sigma / 2 radians), kept when the path gets shorter and both of the vertex's motions pass the
    planner's check: slides a bend along an obstacle to the corner that shortcuts between the
    path's own points cannot reach (as OMPL's perturbPath). Seeded."""
    np.random.seed(seed)
    p = poses.copy()
    n = p.shape[0]
    if n < 3:
        return p
    for _ in range(tries):
        k = 1 + int(np.random.random() * (n - 2))
        a0, a1, a2 = p[k - 1, 0], p[k - 1, 1], p[k - 1, 2]
        c0, c1, c2 = p[k + 1, 0], p[k + 1, 1], p[k + 1, 2]
        old = math.hypot(p[k, 0] - a0, p[k, 1] - a1) + math.hypot(c0 - p[k, 0], c1 - p[k, 1]) \
            + YAW_WEIGHT * (abs(wrap_delta(p[k, 2] - a2)) + abs(wrap_delta(c2 - p[k, 2])))
        x = p[k, 0] + sigma * np.random.standard_normal()
        y = p[k, 1] + sigma * np.random.standard_normal()
        yaw = p[k, 2] + 0.5 * sigma * np.random.standard_normal()
        yaw = (yaw + math.pi) % (2.0 * math.pi) - math.pi
        new = math.hypot(x - a0, y - a1) + math.hypot(c0 - x, c1 - y) \
            + YAW_WEIGHT * (abs(wrap_delta(yaw - a2)) + abs(wrap_delta(c2 - yaw)))
        if new >= old - 1e-9:
            continue
        if motion_free(cmap, occ, fp, ox, oy, inv_res, margin, radius, step,
                       a0, a1, a2, x, y, yaw) <= 0:
            continue
        if motion_free(cmap, occ, fp, ox, oy, inv_res, margin, radius, step,
                       x, y, yaw, c0, c1, c2) <= 0:
            continue
        p[k, 0], p[k, 1], p[k, 2] = x, y, yaw
    return p
