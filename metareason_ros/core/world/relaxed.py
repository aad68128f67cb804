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
