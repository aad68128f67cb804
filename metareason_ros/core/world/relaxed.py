"""The relaxed reachability of a C-space map: shortest routes over the cells where the robot
fits at some yaw (``CSpaceMap.passable``).

Every pose of a collision-free path lies in such a cell, so these routes are a relaxation of
the planning problem: no route means no path at all (the planner's NO_VALID_PATH), and a
route's length is a lower bound of a path's (the lattice optimum's A* heuristic).
"""
import heapq
import math

import numba
import numpy as np

jit = numba.njit(cache=True, nogil=True)
INF = math.inf


@jit
def relaxed_distance(passable, res, goal_x, goal_y, tol, ox, oy):
    """Octile Dijkstra distance (metres) from every cell to the cells within ``tol`` of the goal,
    over cells where some yaw is not BLOCKED: a lower bound of the lattice's cost-to-go."""
    h, w = passable.shape
    dist = np.full(h * w, INF)
    done = np.zeros(h * w, dtype=np.uint8)
    heap = [(0.0, 0)]
    heap.pop()
    for r in range(h):
        for c in range(w):
            x = ox + (c + 0.5) * res
            y = oy + (r + 0.5) * res
            if passable[r, c] and math.hypot(x - goal_x, y - goal_y) <= tol:
                dist[r * w + c] = 0.0
                heapq.heappush(heap, (0.0, r * w + c))
    diag = math.sqrt(2.0) * res
    while len(heap) > 0:
        d, s = heapq.heappop(heap)
        if done[s]:
            continue
        done[s] = 1
        r = s // w
        c = s - r * w
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if dr == 0 and dc == 0:
                    continue
                rr = r + dr
                cc = c + dc
                if rr < 0 or cc < 0 or rr >= h or cc >= w or not passable[rr, cc]:
                    continue
                nd = d + (diag if dr != 0 and dc != 0 else res)
                t = rr * w + cc
                if nd < dist[t]:
                    dist[t] = nd
                    heapq.heappush(heap, (nd, t))
    return dist


MAX_ROUTE_CELLS = 1 << 20  # the route search runs on at most ~1 M cells (coarsened beyond)


def coarsening(shape) -> int:
    """The block size f that brings a (h, w) grid to at most MAX_ROUTE_CELLS cells."""
    h, w = shape
    return max(1, int(math.ceil(math.sqrt(h * w / MAX_ROUTE_CELLS))))


@jit
def coarse_passable(passable, f):
    """Blocks of f x f cells, passable where any of their cells is: a relaxation again (a route
    over cells maps to one over their blocks), so no coarse route still means no path."""
    h, w = passable.shape
    H = (h + f - 1) // f
    W = (w + f - 1) // f
    out = np.zeros((H, W), dtype=np.uint8)
    for r in range(h):
        for c in range(w):
            if passable[r, c]:
                out[r // f, c // f] = 1
    return out


@jit
def _route_astar(grid, res, sc, sr, gx, gy, tol, ox, oy):
    """Octile A* over ``grid`` (cells of ``res`` m from (ox, oy)) from cell (sr, sc) to any
    passable cell whose centre lies within ``tol`` of (gx, gy); the route's cells (start first)
    as an (n, 2) array of row, col, or an empty one when none exists."""
    h, w = grid.shape
    n = h * w
    g = np.full(n, INF)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.uint8)
    s = sr * w + sc
    g[s] = 0.0
    heap = [(0.0, s)]
    diag = math.sqrt(2.0) * res
    goal = -1
    while len(heap) > 0:
        f_, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = 1
        r = u // w
        c = u - r * w
        x = ox + (c + 0.5) * res
        y = oy + (r + 0.5) * res
        if math.hypot(x - gx, y - gy) <= tol:
            goal = u
            break
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if dr == 0 and dc == 0:
                    continue
                rr = r + dr
                cc = c + dc
                if rr < 0 or cc < 0 or rr >= h or cc >= w or grid[rr, cc] == 0:
                    continue
                v = rr * w + cc
                nd = g[u] + (diag if dr != 0 and dc != 0 else res)
                if nd < g[v]:
                    g[v] = nd
                    parent[v] = u
                    vx = ox + (cc + 0.5) * res - gx
                    vy = oy + (rr + 0.5) * res - gy
                    ax, ay = abs(vx), abs(vy)
                    hcost = max(ax, ay) + (math.sqrt(2.0) - 1.0) * min(ax, ay) - tol
                    heapq.heappush(heap, (nd + max(hcost, 0.0), v))
    if goal < 0:
        return np.zeros((0, 2), dtype=np.int64)
    k = 0
    u = goal
    while u >= 0:
        k += 1
        u = parent[u]
    out = np.empty((k, 2), dtype=np.int64)
    u = goal
    for i in range(k - 1, -1, -1):
        out[i, 0] = u // w
        out[i, 1] = u - (u // w) * w
        u = parent[u]
    return out


def relaxed_route(passable, res, start, goal, tol, ox, oy):
    """A relaxed 2D route from ``start`` to within ``tol`` of ``goal`` over the passable cells
    (coarsened to at most MAX_ROUTE_CELLS blocks): an (n, 2) array of x, y points (block
    centres, the exact start and goal at the ends), or None when no route exists, which proves
    that no path does. Used to guide sampling and to tell NO_VALID_PATH from TIMEOUT fast."""
    f = coarsening(passable.shape)
    grid = coarse_passable(passable, f) if f > 1 else passable.astype(np.uint8)
    cres = res * f
    sc, sr = int((start[0] - ox) / cres), int((start[1] - oy) / cres)
    h, w = grid.shape
    if not (0 <= sr < h and 0 <= sc < w) or not grid[sr, sc]:
        return None
    cells = _route_astar(grid, cres, sc, sr, float(goal[0]), float(goal[1]),
                         float(tol) + cres * math.sqrt(0.5), ox, oy)
    if not len(cells):
        return None
    pts = np.column_stack((ox + (cells[:, 1] + 0.5) * cres, oy + (cells[:, 0] + 0.5) * cres))
    pts[0] = start[:2]
    return np.vstack((pts, np.asarray(goal[:2], float)[None, :]))
