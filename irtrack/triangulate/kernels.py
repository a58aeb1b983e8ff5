"""n-view triangulation in compiled code, per point (triangulation.triangulate_from).

    triangulate_start   triangulation.triangulate's method "reweighted" from a start: DLT
                        with reprojection weights, bad views rejected (its numpy twin)
    _dlt, _solve3       one point's weighted DLT normal equations and their 3 x 3 solve
                        (the correspondence search's growth uses them too)

Arrays: observations (n_cams, n, 2) ideal normalised, NaN where none; world points (m, 3)
[mm]; extrinsics (n_cams, 3, 4) [R | t]; focal_px (n_cams,). Sums run in loops, numpy's in
matrix products, so the pair agrees to rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from irtrack.records.camera_kernels import normalised_in_camera


@njit(cache=True, error_model="numpy")
def _solve3(M, b):
    """x of M x = b for a 3 x 3 M (Gaussian elimination, partial pivoting); NaN when
    singular. M and b are overwritten."""
    for col in range(3):
        piv = col
        for r in range(col + 1, 3):
            if abs(M[r, col]) > abs(M[piv, col]):
                piv = r
        if M[piv, col] == 0 or not np.isfinite(M[piv, col]):
            return np.nan, np.nan, np.nan
        if piv != col:
            for q in range(3):
                M[col, q], M[piv, q] = M[piv, q], M[col, q]
            b[col], b[piv] = b[piv], b[col]
        for r in range(col + 1, 3):
            f = M[r, col] / M[col, col]
            for q in range(col, 3):
                M[r, q] -= f * M[col, q]
            b[r] -= f * b[col]
    x2 = b[2] / M[2, 2]
    x1 = (b[1] - M[1, 2] * x2) / M[1, 1]
    x0 = (b[0] - M[0, 1] * x1 - M[0, 2] * x2) / M[0, 0]
    return x0, x1, x2


@njit(cache=True, error_model="numpy")
def _dlt(extrinsics, obs, j, used, weights2, M, b):
    """The inhomogeneous DLT (X_4 = 1) of point j over the used views, each view's rows
    x P2 - P0, y P2 - P1 weighted by sqrt(weights2[c]) (triangulation.normal_matrices and
    solve_normal) -> X (3 floats) [mm]."""
    for r in range(3):
        b[r] = 0.0
        for q in range(3):
            M[r, q] = 0.0
    for c in range(extrinsics.shape[0]):
        if not used[c]:
            continue
        w2 = weights2[c]
        x, y = obs[c, j, 0], obs[c, j, 1]
        # A^T A of the two rows: w^2 [(x^2 + y^2) P2 P2^T - x (P2 P0^T + P0 P2^T)
        #                          - y (P2 P1^T + P1 P2^T) + P0 P0^T + P1 P1^T]
        r2 = x * x + y * y
        for r in range(3):
            p0r, p1r, p2r = extrinsics[c, 0, r], extrinsics[c, 1, r], extrinsics[c, 2, r]
            for q in range(4):
                p0q, p1q, p2q = extrinsics[c, 0, q], extrinsics[c, 1, q], extrinsics[c, 2, q]
                a = w2 * (r2 * p2r * p2q - x * (p2r * p0q + p0r * p2q)
                          - y * (p2r * p1q + p1r * p2q) + p0r * p0q + p1r * p1q)
                if q < 3:
                    M[r, q] += a
                else:
                    b[r] -= a
    return _solve3(M, b)


@njit(cache=True, error_model="numpy")
def _reweighted(extrinsics, focal_px, obs, j, used, X, iterations, w2, M, b):
    """Iteratively reweighted DLT of point j from X (3,) [mm] (NaN: from the plain DLT):
    each view weighted by (f / z)^2 at the current estimate, `iterations` times (the
    rows' residual is then the reprojection error [px]); X overwritten."""
    if not np.isfinite(X[0]):
        for c in range(extrinsics.shape[0]):
            w2[c] = 1.0
        X[0], X[1], X[2] = _dlt(extrinsics, obs, j, used, w2, M, b)
    for _ in range(iterations):
        for c in range(extrinsics.shape[0]):
            z = extrinsics[c, 2, 0] * X[0] + extrinsics[c, 2, 1] * X[1] \
                + extrinsics[c, 2, 2] * X[2] + extrinsics[c, 2, 3]
            w2[c] = focal_px[c] ** 2 / (z * z) if used[c] and z > 0 else 0.0
        X[0], X[1], X[2] = _dlt(extrinsics, obs, j, used, w2, M, b)


@njit(cache=True, error_model="numpy")
def _view_errors(extrinsics, focal_px, obs, j, used, X, err):
    """err (n_cams,) <- the reprojection error [px] of point X in each used view (NaN
    behind it); NaN where not used -> the worst (NaN if any used view's is)."""
    worst = 0.0
    for c in range(extrinsics.shape[0]):
        if not used[c]:
            err[c] = np.nan
            continue
        x, y, z = normalised_in_camera(extrinsics, c, X[0], X[1], X[2])
        if not z > 0:
            err[c] = np.nan
            worst = np.nan
            continue
        dx = x - obs[c, j, 0]
        dy = y - obs[c, j, 1]
        err[c] = math.sqrt(dx * dx + dy * dy) * focal_px[c]
        if err[c] > worst:
            worst = err[c]
    return worst


CONSISTENT_VIEWS = 3  # views the consistency test keeps at least
SUBSET_SEARCH_VIEWS = 8  # up to this many views, the largest consistent subset is searched


@njit(cache=True, error_model="numpy")
def _worst_score(extrinsics, focal_px, obs, j, used, X, iterations, consistency_px, w2, M, b,
                 Xo):
    """(score, view) of the used view of point j the others contradict most: its error
    against the point the other used views give (reweighted DLT from X) over its
    consistency_px [px]; (0, -1) when none is tested."""
    worst, arg = 0.0, -1
    for c in range(obs.shape[0]):
        if not used[c] or not consistency_px[c] > 0:
            continue
        used[c] = False
        Xo[0], Xo[1], Xo[2] = X[0], X[1], X[2]
        _reweighted(extrinsics, focal_px, obs, j, used, Xo, iterations, w2, M, b)
        used[c] = True
        x, y, z = normalised_in_camera(extrinsics, c, Xo[0], Xo[1], Xo[2])
        if not z > 0:
            continue
        dx, dy = x - obs[c, j, 0], y - obs[c, j, 1]
        score = math.sqrt(dx * dx + dy * dy) * focal_px[c] / consistency_px[c]
        if score > worst:
            worst, arg = score, c
    return worst, arg


@njit(cache=True, error_model="numpy")
def consistent_views(extrinsics, focal_px, obs, j, used, X, iterations, consistency_px, nv,
                     w2, M, b, Xo, e):
    """Drop the views of point j that the others contradict; the views left (int).

    A used view's score is its error against the point triangulated from the other used
    views alone (reweighted DLT from X) over its consistency_px [px]; a set of views is
    consistent when no score is > 1. A view biased by d px (an LED partly hidden, a glint
    merged in) shows an error of about d, while in the all-view solution the others absorb
    part of it. When the views of point j are not consistent: with at most
    SUBSET_SEARCH_VIEWS of them, the largest consistent subset of >= CONSISTENT_VIEWS views
    (the smallest RMS error among equals) is kept, so two bad views of five are both found;
    else, or when no subset is consistent, the worst view is dropped while the set is not
    consistent and more than CONSISTENT_VIEWS remain. used and X (the solution) updated.
    Scratch: w2 (n_cams,), M (3, 3), b (3,), Xo (3,), e (n_cams,)."""
    n_cams = obs.shape[0]
    if nv <= CONSISTENT_VIEWS:
        return nv
    worst, drop = _worst_score(extrinsics, focal_px, obs, j, used, X, iterations,
                               consistency_px, w2, M, b, Xo)
    if worst <= 1.0:
        return nv
    if nv <= SUBSET_SEARCH_VIEWS:
        views = np.empty(nv, np.int64)
        k = 0
        for c in range(n_cams):
            if used[c]:
                views[k] = c
                k += 1
        sub = np.zeros(n_cams, np.bool_)
        Xs = np.empty(3)
        for size in range(nv - 1, CONSISTENT_VIEWS - 1, -1):
            best, best_rms = -1, np.inf
            for mask in range(1 << nv):
                count = 0
                for i in range(nv):
                    count += (mask >> i) & 1
                if count != size:
                    continue
                for c in range(n_cams):
                    sub[c] = False
                for i in range(nv):
                    if (mask >> i) & 1:
                        sub[views[i]] = True
                Xs[0], Xs[1], Xs[2] = X[0], X[1], X[2]
                _reweighted(extrinsics, focal_px, obs, j, sub, Xs, iterations, w2, M, b)
                score, _ = _worst_score(extrinsics, focal_px, obs, j, sub, Xs, iterations,
                                        consistency_px, w2, M, b, Xo)
                if score > 1.0:
                    continue
                _view_errors(extrinsics, focal_px, obs, j, sub, Xs, e)
                ss = 0.0
                for c in range(n_cams):
                    if sub[c]:
                        ss += e[c] * e[c]
                if ss < best_rms:
                    best, best_rms = mask, ss
            if best >= 0:
                for i in range(nv):
                    used[views[i]] = (best >> i) & 1 == 1
                _reweighted(extrinsics, focal_px, obs, j, used, X, iterations, w2, M, b)
                return size
    while nv > CONSISTENT_VIEWS and worst > 1.0:
        used[drop] = False
        nv -= 1
        _reweighted(extrinsics, focal_px, obs, j, used, X, iterations, w2, M, b)
        worst, drop = _worst_score(extrinsics, focal_px, obs, j, used, X, iterations,
                                   consistency_px, w2, M, b, Xo)
    return nv


@njit(cache=True, error_model="numpy")
def triangulate_start(extrinsics, focal_px, obs, start_world_mm, iterations,
                      max_view_error_px, min_views, points, rms, n_views, used, err,
                      consistency_px):
    """triangulation.triangulate(method="reweighted", start_world_mm=start) per point:
    the reweighted DLT from the start (NaN rows: from the plain DLT) over every view that
    sees it (obs (n_cams, m, 2) normalised, NaN = unseen), then while its worst view is off
    by more than max_view_error_px [px] and more than min_views remain, that view dropped
    and the point solved again from the plain DLT. Outputs: points (m, 3) [mm], rms (m,)
    [px], n_views (m,) int64, used (n_cams, m) bool, err (n_cams, m) [px] (NaN unseen); a
    point with fewer than min_views agreeing views is NaN, its n_views the views it had.
    Then the view-consistency test (`consistent_views`) with consistency_px (n_cams,) [px]
    (all 0: off)."""
    n_cams = obs.shape[0]
    test = False
    for c in range(n_cams):
        test = test or consistency_px[c] > 0
    Xo = np.empty(3)
    M = np.empty((3, 3))
    b = np.empty(3)
    w2 = np.empty(n_cams)
    X = np.empty(3)
    u = np.empty(n_cams, np.bool_)
    e = np.empty(n_cams)
    for j in range(obs.shape[1]):
        n_avail = 0
        for c in range(n_cams):
            u[c] = np.isfinite(obs[c, j, 0])
            n_avail += u[c]
        nv = n_avail
        if n_avail >= 2:
            X[0], X[1], X[2] = start_world_mm[j, 0], start_world_mm[j, 1], start_world_mm[j, 2]
            if not (np.isfinite(X[1]) and np.isfinite(X[2])):
                X[0] = np.nan
            _reweighted(extrinsics, focal_px, obs, j, u, X, iterations, w2, M, b)
        else:
            X[0], X[1], X[2] = np.nan, np.nan, np.nan
        worst = _view_errors(extrinsics, focal_px, obs, j, u, X, e)
        for _ in range(n_cams - min_views):
            if not (worst > max_view_error_px and nv > min_views):
                break
            drop = 0
            for c in range(n_cams):  # the first worst view
                if u[c] and (not u[drop] or e[c] > e[drop]):
                    drop = c
            u[drop] = False
            nv -= 1
            X[0] = np.nan
            _reweighted(extrinsics, focal_px, obs, j, u, X, iterations, w2, M, b)
            worst = _view_errors(extrinsics, focal_px, obs, j, u, X, e)
        if test and nv > CONSISTENT_VIEWS and worst <= max_view_error_px:
            nv = consistent_views(extrinsics, focal_px, obs, j, u, X, iterations,
                                  consistency_px, nv, w2, M, b, Xo, e)
            worst = _view_errors(extrinsics, focal_px, obs, j, u, X, e)
        failed = nv < min_views or not (worst <= max_view_error_px)
        s = 0.0
        for c in range(n_cams):
            err[c, j] = e[c]
            used[c, j] = u[c] and not failed
            if u[c]:
                s += e[c] * e[c]
        if failed:
            points[j, 0], points[j, 1], points[j, 2] = np.nan, np.nan, np.nan
            rms[j] = np.nan
            n_views[j] = n_avail
        else:
            points[j, 0], points[j, 1], points[j, 2] = X[0], X[1], X[2]
            rms[j] = math.sqrt(s / max(nv, 1))
            n_views[j] = nv
