"""Compiled (numba) kernels of the band-mode C-space map (see collision.CSpaceMap).

A yaw bin's mask is stored as row runs (dy, x0, x1): offsets (dy, x0..x1) of the cell, so "does
the mask at a cell cover an occupied cell" is one difference of a row prefix sum per run. One
union mask (every bin's outer and inner offsets) and one intersection mask (offsets inside
every bin's inner mask) decide most cells for all bins at once; the rest form the band, whose
per-bin classes ``_kernels.state_class`` computes per query from the same runs.
"""
import numba
import numpy as np

from metareason_ros.core.world._kernels import BAND, state_class

jit = numba.njit(cache=True, nogil=True)
pjit = numba.njit(cache=True, nogil=True, parallel=True)


@jit
def mask_runs(masks):
    """Row runs of boolean masks (n, k, k), offsets relative to the centre (k = 2R + 1):
    (ptr (n + 1,), dy, x0, x1); mask b's runs are ptr[b]..ptr[b + 1] - 1."""
    n, k, _ = masks.shape
    R = (k - 1) // 2
    count = 0
    for b in range(n):
        for r in range(k):
            for q in range(k):
                if masks[b, r, q] and (q == 0 or not masks[b, r, q - 1]):
                    count += 1
    ptr = np.zeros(n + 1, dtype=np.int64)
    dy = np.empty(count, dtype=np.int64)
    x0 = np.empty(count, dtype=np.int64)
    x1 = np.empty(count, dtype=np.int64)
    j = 0
    for b in range(n):
        for r in range(k):
            q = 0
            while q < k:
                if masks[b, r, q]:
                    start = q
                    while q + 1 < k and masks[b, r, q + 1]:
                        q += 1
                    dy[j] = r - R
                    x0[j] = start - R
                    x1[j] = q - R
                    j += 1
                q += 1
        ptr[b + 1] = j
    return ptr, dy, x0, x1


@pjit
def fill_row_prefix(occ, R, pref, rows):
    """pref[pr, j] = occupied cells among padded cells 0..j-1 of padded row pr, for each pr in
    ``rows``; the padding (R cells on every side) counts as occupied, as off the map is."""
    h, w = occ.shape
    W = w + 2 * R
    for i in numba.prange(rows.shape[0]):
        pr = rows[i]
        g = pr - R
        acc = 0
        pref[pr, 0] = 0
        if g < 0 or g >= h:
            for j in range(W):
                pref[pr, j + 1] = j + 1
            continue
        for j in range(W):
            if j < R or j >= R + w:
                acc += 1
            elif occ[g, j - R]:
                acc += 1
            pref[pr, j + 1] = acc
    return pref


@jit
def _hits(pref, rr, cc, dy, x0, x1):
    for j in range(dy.shape[0]):
        r = rr + dy[j]
        if np.int64(pref[r, cc + x1[j] + 1]) - np.int64(pref[r, cc + x0[j]]) > 0:
            return True
    return False


@jit
def _classify_cell(pref, R, udy, ux0, ux1, idy, ix0, ix1, r, c):
    rr = r + R
    cc = c + R
    if _hits(pref, rr, cc, idy, ix0, ix1):
        return 2
    if _hits(pref, rr, cc, udy, ux0, ux1):
        return BAND
    return 0


@pjit
def classify_cells(pref, R, udy, ux0, ux1, idy, ix0, ix1, cells):
    """Every cell: BLOCKED (2) where the intersection mask covers an occupied cell (every bin
    BLOCKED), FREE (0) where the union mask covers none (every bin FREE), else BAND.

    A cell whose whole (2R + 1)-square holds no occupied cell is FREE at once: a summed-area
    table (built from the row prefix, column by column) answers that in four reads, and most
    cells of a map are such."""
    h, w = cells.shape
    H, W1 = pref.shape
    sat = np.empty((H + 1, W1), dtype=np.int32)
    for c in numba.prange(W1):
        acc = 0
        sat[0, c] = 0
        for r in range(H):
            acc += np.int64(pref[r, c])
            sat[r + 1, c] = acc
    k = 2 * R + 1
    for r in numba.prange(h):
        for c in range(w):
            # padded rows r .. r + 2R and columns c .. c + 2R: the square about (r + R, c + R)
            box = (np.int64(sat[r + k, c + k]) - np.int64(sat[r, c + k])
                   - np.int64(sat[r + k, c]) + np.int64(sat[r, c]))
            if box == 0:
                cells[r, c] = 0
            else:
                cells[r, c] = _classify_cell(pref, R, udy, ux0, ux1, idy, ix0, ix1, r, c)


@pjit
def classify_rects(pref, R, udy, ux0, ux1, idy, ix0, ix1, cells, rects):
    """``classify_cells`` on the rectangles (r0, r1, c0, c1) only (an incremental update)."""
    for i in numba.prange(rects.shape[0]):
        for r in range(rects[i, 0], rects[i, 1]):
            for c in range(rects[i, 2], rects[i, 3]):
                cells[r, c] = _classify_cell(pref, R, udy, ux0, ux1, idy, ix0, ix1, r, c)


@pjit
def passable_cells(cmap, h, w):
    """Cells where some yaw bin is not BLOCKED (see CSpaceMap.passable)."""
    out = np.zeros((h, w), dtype=np.bool_)
    n = cmap[3].shape[0] - 1
    cells = cmap[1]
    for r in numba.prange(h):
        for c in range(w):
            k = cells[r, c]
            if k != BAND:  # FREE or BLOCKED at every yaw: the cell byte says it
                out[r, c] = k != 2
                continue
            for b in range(n):
                if state_class(cmap, b, r, c) != 2:
                    out[r, c] = True
                    break
    return out


@pjit
def materialise(cmap, h, w):
    """The full (n_yaw, h, w) cube of a band-mode map."""
    n = cmap[3].shape[0] - 1
    out = np.empty((n, h, w), dtype=np.uint8)
    for r in numba.prange(h):
        for b in range(n):
            for c in range(w):
                out[b, r, c] = state_class(cmap, b, r, c)
    return out


@jit
def classes_at(cmap, h, w, b, row, col):
    """Vectorised state_class; BLOCKED off the map."""
    out = np.empty(b.shape[0], dtype=np.uint8)
    for i in range(b.shape[0]):
        if row[i] < 0 or col[i] < 0 or row[i] >= h or col[i] >= w:
            out[i] = 2
        else:
            out[i] = state_class(cmap, b[i], row[i], col[i])
    return out
