"""The acquisition's correspondence search in compiled code, with spatial indexes.

One pass of irtrack.correspond.search's search (its numpy twin, `correspond_reference`, states
the algorithm; the tests compare them): candidate pairs by epipolar distance in every
camera pair, each triangulated and grown into the views where its projection lands on a
free observation, duplicates merged, the hypotheses triangulated over their views with
bad-view rejection and accepted greedily (most views, then smallest error), each
observation at most once. Two indexes make it scale with cameras C and observations n
per camera:

- epipolar candidates: in camera j every epipolar line of camera i passes through the
  epipole e_j, so an observation lies within tol of the line of angle phi only if its
  own angle about e_j is within asin(tol / r_min) of phi (r_min: the nearest observation
  to e_j). The observations sorted by angle, each line's candidates are a binary search
  away: O(n log n + k) per pair for its k candidates instead of O(n^2). A pair whose
  epipole lies among its observations (an angle window too wide to help) or at infinity
  is tested pair by pair.
- growth: the free observations of each camera on a grid of cells one tolerance wide,
  sorted by cell, so the nearest observation within tolerance of a projection is among
  the 3 x 3 cells around it: O(log n) per camera and hypothesis instead of O(n).

Per pass: O(C^2 n log n) epipolar work, K = O(C^2 n) candidates (each true point gives
one per camera pair), O(K C log n) growth, O(K C log K) to merge duplicates, O(U C) to
triangulate the U distinct hypotheses, O(U log U + U C) to accept.

Arrays: obs (C, n, 2) ideal normalised coordinates, NaN where padded or not free;
extrinsics (C, 3, 4) [R | t] [mm]; focal_px (C,) [px]; tolerances in pixels [px].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from irtrack.records.camera_kernels import normalised_in_camera
from irtrack.triangulate.kernels import _dlt, triangulate_start

MAX_WINDOW_RAD = 0.25  # an angle window wider than this: test the pair's observations all


@njit(cache=True, error_model="numpy")
def _essential(extrinsics, i, j, E):
    """E (3, 3) <- the essential matrix with x_j^T E x_i = 0 (correspond._essential)."""
    R = np.empty((3, 3))
    t = np.empty(3)
    for r in range(3):
        for q in range(3):
            R[r, q] = 0.0
            for s in range(3):  # R = Rj Ri^T
                R[r, q] += extrinsics[j, r, s] * extrinsics[i, q, s]
    for r in range(3):  # t = tj - R ti
        t[r] = extrinsics[j, r, 3]
        for q in range(3):
            t[r] -= R[r, q] * extrinsics[i, q, 3]
    for q in range(3):  # E = [t]x R
        E[0, q] = -t[2] * R[1, q] + t[1] * R[2, q]
        E[1, q] = t[2] * R[0, q] - t[0] * R[2, q]
        E[2, q] = -t[1] * R[0, q] + t[0] * R[1, q]


@njit(cache=True, error_model="numpy")
def _epipolar_px(E, focal_px, i, j, xi, yi, xj, yj):
    """Symmetric epipolar distance [px] of one pair (correspond.epipolar_distance_px)."""
    lj0 = E[0, 0] * xi + E[0, 1] * yi + E[0, 2]  # line in j: E x_i
    lj1 = E[1, 0] * xi + E[1, 1] * yi + E[1, 2]
    lj2 = E[2, 0] * xi + E[2, 1] * yi + E[2, 2]
    li0 = xj * E[0, 0] + yj * E[1, 0] + E[2, 0]  # line in i: E^T x_j
    li1 = xj * E[0, 1] + yj * E[1, 1] + E[2, 1]
    alg = abs(lj0 * xj + lj1 * yj + lj2)
    return max(alg / math.hypot(li0, li1) * focal_px[i], alg / math.hypot(lj0, lj1) * focal_px[j])


@njit(cache=True, error_model="numpy")
def _angle(dy, dx):
    """Angle of a direction modulo pi, in [0, pi)."""
    a = math.atan2(dy, dx)
    return a + math.pi if a < 0 else (0.0 if a >= math.pi else a)


@njit(cache=True, error_model="numpy")
def pair_candidates(extrinsics, focal_px, obs, i, j, tol_px, out, n_out):
    """Appends to out (cap, 2) int64 from row n_out every (a, b) of free observations of
    cameras i and j whose symmetric epipolar distance is < tol_px -> rows after."""
    E = np.empty((3, 3))
    _essential(extrinsics, i, j, E)
    n = obs.shape[1]
    # epipole in j: camera i's centre -Ri^T ti seen from camera j
    ex = np.empty(3)
    for r in range(3):
        ex[r] = extrinsics[j, r, 3]
        for q in range(3):
            centre = 0.0
            for s in range(3):
                centre -= extrinsics[i, s, q] * extrinsics[i, s, 3]
            ex[r] += extrinsics[j, r, q] * centre
    free_j = np.empty(n, np.int64)
    m = 0
    for b in range(n):
        if np.isfinite(obs[j, b, 0]):
            free_j[m] = b
            m += 1
    window = np.inf
    if m and abs(ex[2]) > 1e-12 * (abs(ex[0]) + abs(ex[1]) + abs(ex[2])):
        eu, ev = ex[0] / ex[2], ex[1] / ex[2]
        r_min = np.inf
        for q in range(m):
            r_min = min(r_min, math.hypot(obs[j, free_j[q], 0] - eu, obs[j, free_j[q], 1] - ev))
        s = tol_px / focal_px[j] / r_min
        if s < math.sin(MAX_WINDOW_RAD):
            window = math.asin(s) * (1.0 + 1e-9) + 1e-12
    if window == np.inf:  # no useful index: every pair tested
        for a in range(n):
            if not np.isfinite(obs[i, a, 0]):
                continue
            for q in range(m):
                b = free_j[q]
                if _epipolar_px(E, focal_px, i, j, obs[i, a, 0], obs[i, a, 1], obs[j, b, 0],
                                obs[j, b, 1]) < tol_px:
                    out[n_out, 0] = a
                    out[n_out, 1] = b
                    n_out += 1
        return n_out
    angle = np.empty(m)
    for q in range(m):
        angle[q] = _angle(obs[j, free_j[q], 1] - ev, obs[j, free_j[q], 0] - eu)
    order = np.argsort(angle)
    sorted_angle = angle[order]
    hits = np.empty(m, np.int64)
    for a in range(n):
        xa, ya = obs[i, a, 0], obs[i, a, 1]
        if not np.isfinite(xa):
            continue
        lj0 = E[0, 0] * xa + E[0, 1] * ya + E[0, 2]
        lj1 = E[1, 0] * xa + E[1, 1] * ya + E[1, 2]
        phi = _angle(lj0, -lj1)  # direction (-l1, l0) of the line l0 x + l1 y + l2 = 0
        n_hits = 0
        for lo, hi in ((phi - window, phi + window), (phi - window + math.pi,
                                                      phi + window + math.pi),
                       (phi - window - math.pi, phi + window - math.pi)):
            k0 = np.searchsorted(sorted_angle, lo)
            k1 = np.searchsorted(sorted_angle, hi, side="right")
            for k in range(k0, k1):
                hits[n_hits] = free_j[order[k]]
                n_hits += 1
        hits[:n_hits].sort()  # the pairs in observation order, as the exhaustive test
        for k in range(n_hits):
            b = hits[k]
            if k and b == hits[k - 1]:
                continue
            if _epipolar_px(E, focal_px, i, j, xa, ya, obs[j, b, 0], obs[j, b, 1]) < tol_px:
                out[n_out, 0] = a
                out[n_out, 1] = b
                n_out += 1
    return n_out


@njit(cache=True, error_model="numpy")
def camera_grid(obs, c, tol, start, members, box):
    """The free observations of camera c bucketed on a grid of about one observation per
    cell (cells >= 2 tol wide, normalised): box (5,) <- (x0, y0, cell, nx, ny); start
    (>= nx ny + 1,) and members (n,) int64 <- the observations of cell (gx, gy) =
    members[start[k]:start[k + 1]], k = gy nx + gx, in observation order. -> the
    number of cells (0 when the camera has no free observation)."""
    n = obs.shape[1]
    x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
    m = 0
    for b in range(n):
        x, y = obs[c, b, 0], obs[c, b, 1]
        if np.isfinite(x):
            x0, y0, x1, y1 = min(x0, x), min(y0, y), max(x1, x), max(y1, y)
            m += 1
    if m == 0:
        box[0], box[1], box[2], box[3], box[4] = 0.0, 0.0, 1.0, 0.0, 0.0
        return 0
    cell = max(2.0 * tol, math.sqrt(max((x1 - x0) * (y1 - y0), 1e-300) / m))
    nx = min(int((x1 - x0) / cell) + 1, start.shape[0] // 2)
    ny = min(int((y1 - y0) / cell) + 1, (start.shape[0] - 1) // nx)
    cell = max(cell, (x1 - x0) / nx * (1.0 + 1e-12), (y1 - y0) / ny * (1.0 + 1e-12))
    box[0], box[1], box[2], box[3], box[4] = x0, y0, cell, nx, ny
    start[:nx * ny + 1] = 0
    for b in range(n):
        if np.isfinite(obs[c, b, 0]):
            k = min(int((obs[c, b, 1] - y0) / cell), ny - 1) * nx \
                + min(int((obs[c, b, 0] - x0) / cell), nx - 1)
            start[k + 1] += 1
    for k in range(nx * ny):
        start[k + 1] += start[k]
    fill = start[:nx * ny].copy()
    for b in range(n):
        if np.isfinite(obs[c, b, 0]):
            k = min(int((obs[c, b, 1] - y0) / cell), ny - 1) * nx \
                + min(int((obs[c, b, 0] - x0) / cell), nx - 1)
            members[fill[k]] = b
            fill[k] += 1
    return nx * ny


@njit(cache=True, error_model="numpy")
def _nearest_in_grid(obs, c, start, members, box, tol, x, y):
    """(index, squared distance) of the free observation of camera c nearest (x, y) among
    those of the grid cells within tol of it (the first in observation order on ties);
    (-1, inf) when none."""
    x0, y0, cell = box[0], box[1], box[2]
    nx, ny = int(box[3]), int(box[4])
    gx0 = max(int(math.floor((x - tol - x0) / cell)), 0)
    gx1 = min(int(math.floor((x + tol - x0) / cell)), nx - 1)
    gy0 = max(int(math.floor((y - tol - y0) / cell)), 0)
    gy1 = min(int(math.floor((y + tol - y0) / cell)), ny - 1)
    best = np.inf
    arg = -1
    for gy in range(gy0, gy1 + 1):
        for gx in range(gx0, gx1 + 1):
            k = gy * nx + gx
            for q in range(start[k], start[k + 1]):
                b = members[q]
                dx = x - obs[c, b, 0]
                dy = y - obs[c, b, 1]
                d2 = dx * dx + dy * dy
                if d2 < best or (d2 == best and b < arg):
                    best = d2
                    arg = b
    return arg, best


@njit(cache=True, error_model="numpy")
def grow_seeds(extrinsics, focal_px, obs, seeds, n_seeds, reproj_tol_px, min_views, support):
    """Each seed (n_seeds, 4) int64 rows (camera i, observation a, camera j, observation b)
    triangulated by the plain two-view DLT and, when in front of both cameras, grown into
    every other camera whose nearest free observation to its projection is within
    reproj_tol_px; support (cap, C) int64 <- the rows of the seeds with >= min_views views
    (-1: camera not in it) -> their count. A seed whose two observations both belong to
    the last hypothesis kept that holds either is not grown again: it is another camera
    pair of a point already grown (a point seen by v cameras would otherwise grow
    v (v - 1) / 2 times into the same support)."""
    n_cams, n = obs.shape[0], obs.shape[1]
    tols = np.empty(n_cams)
    starts = np.empty((n_cams, 4 * n + 8), np.int64)
    members = np.empty((n_cams, n), np.int64)
    boxes = np.empty((n_cams, 5))
    for c in range(n_cams):
        tols[c] = reproj_tol_px / focal_px[c]
        camera_grid(obs, c, tols[c], starts[c], members[c], boxes[c])
    used = np.zeros(n_cams, np.bool_)
    w2 = np.ones(n_cams)
    M = np.empty((3, 3))
    b3 = np.empty(3)
    row = np.empty(n_cams, np.int64)
    pair = np.empty((n_cams, 1, 2))
    owner = np.full((n_cams, n), -1, np.int64)  # the last hypothesis kept holding each
    n_kept = 0
    for s in range(n_seeds):
        i, a, j, b = seeds[s, 0], seeds[s, 1], seeds[s, 2], seeds[s, 3]
        h = owner[i, a]
        if h >= 0 and support[h, j] == b:
            continue
        h = owner[j, b]
        if h >= 0 and support[h, i] == a:
            continue
        for c in range(n_cams):
            used[c] = c == i or c == j
            row[c] = -1
        row[i] = a
        row[j] = b
        pair[i, 0, 0], pair[i, 0, 1] = obs[i, a, 0], obs[i, a, 1]
        pair[j, 0, 0], pair[j, 0, 1] = obs[j, b, 0], obs[j, b, 1]
        X, Y, Z = _dlt(extrinsics, pair, 0, used, w2, M, b3)
        if not (np.isfinite(X) and np.isfinite(Y) and np.isfinite(Z)):
            continue
        zi = extrinsics[i, 2, 0] * X + extrinsics[i, 2, 1] * Y + extrinsics[i, 2, 2] * Z \
            + extrinsics[i, 2, 3]
        zj = extrinsics[j, 2, 0] * X + extrinsics[j, 2, 1] * Y + extrinsics[j, 2, 2] * Z \
            + extrinsics[j, 2, 3]
        if not (zi > 0 and zj > 0):
            continue
        n_views = 2
        for c in range(n_cams):
            if c == i or c == j:
                continue
            x, y, z = normalised_in_camera(extrinsics, c, X, Y, Z)
            if not z > 0:
                continue
            k, d2 = _nearest_in_grid(obs, c, starts[c], members[c], boxes[c], tols[c], x, y)
            if k >= 0 and math.sqrt(d2) * focal_px[c] < reproj_tol_px:
                row[c] = k
                n_views += 1
        if n_views >= min_views:
            for c in range(n_cams):
                support[n_kept, c] = row[c]
                if row[c] >= 0:
                    owner[c, row[c]] = n_kept
            n_kept += 1
    return n_kept


@njit(cache=True, error_model="numpy")
def unique_rows(rows, n):
    """The distinct rows of rows[:n] (n, C) int64 in lexicographic order (np.unique(...,
    axis=0)) -> (u, C) int64."""
    order = np.arange(n)
    for c in range(rows.shape[1] - 1, -1, -1):  # stable sorts, last column first
        order = order[np.argsort(rows[order, c], kind="mergesort")]
    out = np.empty((n, rows.shape[1]), np.int64)
    u = 0
    for k in range(n):
        r = order[k]
        if u:
            same = True
            for c in range(rows.shape[1]):
                if rows[r, c] != out[u - 1, c]:
                    same = False
                    break
            if same:
                continue
        for c in range(rows.shape[1]):
            out[u, c] = rows[r, c]
        u += 1
    return out[:u]


@njit(cache=True, error_model="numpy")
def search_pass(extrinsics, focal_px, obs, taken, epipolar_tol_px, reproj_tol_px, min_views):
    """One pass: candidates, growth, merge, triangulation and greedy acceptance over the
    free observations (obs NaN where taken, taken (C, n) bool, updated with the accepted
    ones). Returns the accepted hypotheses: support (u, C) int64 (-1 = not seen), points
    (u, 3) [mm], rms (u,) [px], n_views (u,), used (C, u) bool, err (C, u) [px]."""
    n_cams, n = obs.shape[0], obs.shape[1]
    seeds = np.empty((max(4 * n * n_cams, 16), 4), np.int64)
    pairs = np.empty((max(n * n, 1), 2), np.int64)
    n_seeds = 0
    for i in range(n_cams):
        for j in range(i + 1, n_cams):
            n_pairs = pair_candidates(extrinsics, focal_px, obs, i, j, epipolar_tol_px, pairs, 0)
            if n_seeds + n_pairs > seeds.shape[0]:
                more = np.empty((2 * (n_seeds + n_pairs), 4), np.int64)
                more[:n_seeds] = seeds[:n_seeds]
                seeds = more
            for k in range(n_pairs):
                seeds[n_seeds, 0] = i
                seeds[n_seeds, 1] = pairs[k, 0]
                seeds[n_seeds, 2] = j
                seeds[n_seeds, 3] = pairs[k, 1]
                n_seeds += 1
    support = np.empty((max(n_seeds, 1), n_cams), np.int64)
    n_kept = grow_seeds(extrinsics, focal_px, obs, seeds, n_seeds, reproj_tol_px, min_views,
                        support)
    hyp = unique_rows(support, n_kept)
    u = hyp.shape[0]
    grown = np.full((n_cams, u, 2), np.nan)
    for h in range(u):
        for c in range(n_cams):
            if hyp[h, c] >= 0:
                grown[c, h, 0] = obs[c, hyp[h, c], 0]
                grown[c, h, 1] = obs[c, hyp[h, c], 1]
    points, rms, n_views = np.empty((u, 3)), np.empty(u), np.empty(u, np.int64)
    used, err = np.empty((n_cams, u), np.bool_), np.empty((n_cams, u))
    triangulate_start(extrinsics, focal_px, grown, np.full((u, 3), np.nan), 2, reproj_tol_px,
                      min_views, points, rms, n_views, used, err, np.zeros(n_cams))
    # greedy: most views first, then the smallest error (stable: np.lexsort's order)
    key = np.where(np.isfinite(rms), rms, np.inf)  # (the failed ones are skipped below)
    order = np.argsort(key, kind="mergesort")
    order = order[np.argsort(-n_views[order], kind="mergesort")]
    chosen = np.empty(u, np.int64)
    n_chosen = 0
    for h in order:
        if not (np.isfinite(points[h, 0]) and np.isfinite(points[h, 1])
                and np.isfinite(points[h, 2])):
            continue
        free = True
        for c in range(n_cams):
            if used[c, h] and taken[c, hyp[h, c]]:
                free = False
                break
        if not free:
            continue
        for c in range(n_cams):
            if used[c, h]:
                taken[c, hyp[h, c]] = True
        chosen[n_chosen] = h
        n_chosen += 1
    chosen = chosen[:n_chosen]
    return (hyp[chosen], points[chosen], rms[chosen], n_views[chosen], used[:, chosen],
            err[:, chosen])
