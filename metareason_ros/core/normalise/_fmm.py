"""Compiled (numba) fast marching on a 2D grid: the geodesic normaliser's hot path.

Why not scikit-fmm: it always marches the whole grid (31 ms on 250 x 250 here), while a
normaliser needs one distance, from the goal to the start. This march stops as soon as the
start's cell is accepted (its value is final from then on), keeps each cell at most once in an
indexed heap (decrease-key instead of duplicate entries) and runs compiled: about 11 ms for a
whole 250 x 250 grid, less when it stops early. Second-order upwind differences where two
accepted cells are available in a direction (as scikit-fmm's default), first order elsewhere;
the values match scikit-fmm's to its own accuracy (tests).
"""
import math

import numba
import numpy as np

INF = np.inf


@numba.njit(cache=True, nogil=True)
def _sift_up(hv, hi, pos, k, t, j):
    """Move heap entry k (new value t of cell j) up to its place; pos[cell] = heap index."""
    while k > 0:
        p = (k - 1) >> 1
        if hv[p] <= t:
            break
        hv[k] = hv[p]
        hi[k] = hi[p]
        pos[hi[k]] = k
        k = p
    hv[k] = t
    hi[k] = j
    pos[j] = k


@numba.njit(cache=True, nogil=True)
def _pop_min(hv, hi, pos, n):
    """Remove the heap's root (its cell is hi[0]); the last entry sifts down. Returns the new
    size."""
    pos[hi[0]] = -1
    n -= 1
    if n == 0:
        return 0
    lv = hv[n]
    li = hi[n]
    k = 0
    while True:
        c = 2 * k + 1
        if c >= n:
            break
        if c + 1 < n and hv[c + 1] < hv[c]:
            c += 1
        if lv <= hv[c]:
            break
        hv[k] = hv[c]
        hi[k] = hi[c]
        pos[hi[k]] = k
        k = c
    hv[k] = lv
    hi[k] = li
    pos[li] = k
    return n


@numba.njit(cache=True, nogil=True)
def march(free, h, src_r, src_c, stop_r, stop_c):
    """Arrival distance (``h`` per cell) from cell (src_r, src_c) over the True cells of
    ``free``, inf where not reached. Stops once (stop_r, stop_c) is accepted (stop_r < 0: march
    everything). Padded flat arrays: a 2-cell border of blocked cells replaces bounds checks."""
    H, W = free.shape
    Wp = W + 4
    N = (H + 4) * Wp
    T = np.full(N, INF)
    st = np.zeros(N, np.uint8)  # 0 blocked or border, 1 free (far or in the heap), 2 accepted
    pos = np.full(N, -1, np.int32)  # heap index of each cell in the heap, -1 otherwise
    for r in range(H):
        for c in range(W):
            if free[r, c]:
                st[(r + 2) * Wp + c + 2] = 1
    cap = H * W + 1
    hv = np.empty(cap)
    hi = np.empty(cap, np.int32)
    src = (src_r + 2) * Wp + src_c + 2
    stop = (stop_r + 2) * Wp + stop_c + 2 if stop_r >= 0 else -1
    T[src] = 0.0
    hv[0] = 0.0
    hi[0] = src
    pos[src] = 0
    n = 1
    hh = h * h
    offs = (1, -1, Wp, -Wp)
    while n > 0:
        idx = hi[0]
        n = _pop_min(hv, hi, pos, n)
        st[idx] = 2
        if idx == stop:
            break
        for o in offs:
            j = idx + o
            if st[j] != 1:
                continue
            a1 = 0.0
            b1 = 0.0
            t1 = INF
            t2 = INF
            if st[j - 1] == 2:
                t1 = T[j - 1]
                if st[j - 2] == 2 and T[j - 2] <= t1:
                    t2 = T[j - 2]
            if st[j + 1] == 2 and T[j + 1] < t1:
                t1 = T[j + 1]
                t2 = INF
                if st[j + 2] == 2 and T[j + 2] <= t1:
                    t2 = T[j + 2]
            if t1 < INF:
                if t2 < INF:
                    a1 = 2.25
                    b1 = (4.0 * t1 - t2) / 3.0
                else:
                    a1 = 1.0
                    b1 = t1
            a2 = 0.0
            b2 = 0.0
            t1 = INF
            t2 = INF
            if st[j - Wp] == 2:
                t1 = T[j - Wp]
                if st[j - 2 * Wp] == 2 and T[j - 2 * Wp] <= t1:
                    t2 = T[j - 2 * Wp]
            if st[j + Wp] == 2 and T[j + Wp] < t1:
                t1 = T[j + Wp]
                t2 = INF
                if st[j + 2 * Wp] == 2 and T[j + 2 * Wp] <= t1:
                    t2 = T[j + 2 * Wp]
            if t1 < INF:
                if t2 < INF:
                    a2 = 2.25
                    b2 = (4.0 * t1 - t2) / 3.0
                else:
                    a2 = 1.0
                    b2 = t1
            t = INF
            if a1 > 0.0 and a2 > 0.0:
                a = a1 + a2
                b = -2.0 * (a1 * b1 + a2 * b2)
                cc = a1 * b1 * b1 + a2 * b2 * b2 - hh
                disc = b * b - 4.0 * a * cc
                if disc >= 0.0:
                    t = (-b + math.sqrt(disc)) / (2.0 * a)
                    if t < max(b1, b2):
                        t = INF
            if t == INF:
                if a1 > 0.0:
                    t = b1 + h / math.sqrt(a1)
                if a2 > 0.0:
                    t = min(t, b2 + h / math.sqrt(a2))
            if t < T[j]:
                T[j] = t
                k = pos[j]
                if k < 0:
                    k = n
                    n += 1
                _sift_up(hv, hi, pos, k, t, j)
    return T.reshape(H + 4, Wp)[2:H + 2, 2:W + 2].copy()


@numba.njit(cache=True, nogil=True)
def clear_cells(occupied, radius, f):
    """(clear, coarse): ``clear[r, c]`` is True where the cell's centre lies more than ``radius``
    cells from every occupied cell's centre and from the ring of cells just outside the map;
    ``coarse`` (f x f blocks, partial blocks at the far edges padded as not clear) is True where
    all of a block's cells are clear. Exact for the threshold (a bounded search of the
    column-distance transform, O(cells x radius)), several times faster than a full EDT."""
    H, W = occupied.shape
    g = np.empty((H, W), np.int32)  # distance (cells) to the nearest obstacle in the column
    last = np.full(W, -1, np.int32)  # row-major sweeps; the ring below row 0 is an obstacle
    for r in range(H):
        for c in range(W):
            if occupied[r, c]:
                last[c] = r
            g[r, c] = r - last[c]
    nxt = np.full(W, H, np.int32)  # and the ring above the last row
    for r in range(H - 1, -1, -1):
        for c in range(W):
            if occupied[r, c]:
                nxt[c] = r
            if nxt[c] - r < g[r, c]:
                g[r, c] = nxt[c] - r
    r2 = radius * radius
    rc = int(math.ceil(radius))
    k = 2 * rc + 1
    clear = np.zeros((H, W), np.bool_)
    Hc, Wc = -(-H // f), -(-W // f)
    coarse = np.ones((Hc, Wc), np.bool_)
    if H % f:
        coarse[Hc - 1, :] = False
    if W % f:
        coarse[:, Wc - 1] = False
    pre = np.empty(W + 2 * rc, np.int32)  # van Herk / Gil-Werman running minimum of a row
    suf = np.empty(W + 2 * rc, np.int32)
    big = H + W + rc + 1
    for r in range(H):
        n = W + 2 * rc
        b = 0  # position within the current block of k (no modulo in the loop)
        for i in range(n):
            c = i - rc
            v = g[r, c] if 0 <= c < W else big
            pre[i] = v if b == 0 else min(pre[i - 1], v)
            b = b + 1 if b + 1 < k else 0
        b = (n - 1) % k  # block position of the last element
        for i in range(n - 1, -1, -1):
            c = i - rc
            v = g[r, c] if 0 <= c < W else big
            suf[i] = v if (b == k - 1 or i == n - 1) else min(suf[i + 1], v)
            b = b - 1 if b > 0 else k - 1
        for c in range(W):
            ok = not occupied[r, c]
            if ok and ((c + 1) * (c + 1) <= r2 or (W - c) * (W - c) <= r2):
                ok = False  # the rings left and right of the map
            # window [c - rc, c + rc] is [c, c + 2 rc] in the padded row
            if ok and min(suf[c], pre[c + 2 * rc]) <= rc:
                # an obstacle may be within the radius: check each column of the window
                for dx in range(-rc, rc + 1):
                    cc = c + dx
                    if 0 <= cc < W:
                        gv = g[r, cc]
                        if dx * dx + gv * gv <= r2:
                            ok = False
                            break
            clear[r, c] = ok
            if not ok:
                coarse[r // f, c // f] = False
    return clear, coarse


@numba.njit(cache=True, nogil=True)
def max_pool(occupied, y0, y1, x0, x1):
    """(len(y0), len(x0)) float32: 1 where any cell of bin [y0, y1) x [x0, x1) is occupied."""
    out = np.zeros((y0.shape[0], x0.shape[0]), np.float32)
    for i in range(y0.shape[0]):
        for j in range(x0.shape[0]):
            hit = False
            for r in range(y0[i], y1[i]):
                for c in range(x0[j], x1[j]):
                    if occupied[r, c]:
                        hit = True
                        break
                if hit:
                    break
            if hit:
                out[i, j] = 1.0
    return out
