"""The tracker's per-set geometry in compiled code: undistort, project, claim, triangulate.

At 250 frame sets a second the tracking step works on arrays of (n_cams, n_markers); in
numpy each of its stages costs tens of microseconds of call overhead for a few hundred
flops. These kernels do the same arithmetic per point in one compiled call each, and each
has a numpy twin it is tested against (tests/irtrack/test_track_kernels.py):

    undistort_pixels    RigArrays.undistort (cv2.undistortPoints, 10 fixed-point steps)
    project_pixels      RigArrays.project (camera.project_camera_points)
    claim_nearest       correspond.match_predictions (its one-to-one resolution, when two
                        predictions claim one observation, stays in numpy: rare)
    triangulate_start   triangulation.triangulate, method "reweighted" from a start
    gather_claims, track_markers   the tracker's claimed observations and its markers of
                        the set (Tracker.process's numpy steps, the pipeline tests)

Arrays: observations (n_cams, n, 2) ideal normalised coordinates or distorted pixels (u, v)
[px], NaN where none; world points (m, 3) [mm]; extrinsics (n_cams, 3, 4) [R | t];
matrix (n_cams, 3, 3) K [px]; dist (n_cams, 5) k1 k2 p1 p2 k3; focal_px (n_cams,).
Sums run in loops, numpy's in matrix products, so the pairs agree to rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from irtrack.marker_flags import MARKER_FEW_VIEWS, MARKER_TWO_VIEWS, MARKER_VIEW_REJECTED

UNDISTORT_ITERATIONS = 10  # RigArrays.undistort's cv2 criteria: 10 fixed-point steps


@njit(cache=True, error_model="numpy")
def undistort_pixels(matrix, dist, pixels, counts, iterations, out):
    """out (n_cams, max_n, 2) <- the ideal normalised coordinates of pixels (n_cams, max_n,
    2) [px], the first counts[c] of camera c (NaN beyond them and where the pixel is NaN).

    cv2.undistortPoints' fixed point (it ignores a skew term, and so does this):
    x0 = (u - cx) / fx; x <- (x0 - tangential(x)) / radial(x), `iterations` times, left at
    x0 when the radial factor turns negative.
    """
    for c in range(pixels.shape[0]):
        fx, fy, cx, cy = matrix[c, 0, 0], matrix[c, 1, 1], matrix[c, 0, 2], matrix[c, 1, 2]
        ifx, ify = 1.0 / fx, 1.0 / fy
        k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
        for i in range(pixels.shape[1]):
            if i >= counts[c]:
                out[c, i, 0] = np.nan
                out[c, i, 1] = np.nan
                continue
            x0 = (pixels[c, i, 0] - cx) * ifx
            y0 = (pixels[c, i, 1] - cy) * ify
            x, y = x0, y0
            for _ in range(iterations):
                r2 = x * x + y * y
                # 1 / (1 + k1 r^2 + k2 r^4 + k3 r^6)
                icdist = 1.0 / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2)
                if icdist < 0:
                    x, y = x0, y0
                    break
                dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
                dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
                x = (x0 - dx) * icdist
                y = (y0 - dy) * icdist
            out[c, i, 0] = x
            out[c, i, 1] = y


@njit(cache=True, error_model="numpy")
def project_pixels(extrinsics, matrix, dist, points_world_mm, out):
    """out (n_cams, m, 2) <- the distorted pixels (u, v) [px] of points (m, 3) [mm] in
    every camera (camera.project_camera_points, operation for operation); NaN behind a
    camera or where a point is NaN."""
    for c in range(extrinsics.shape[0]):
        fx, fy, cx, cy = matrix[c, 0, 0], matrix[c, 1, 1], matrix[c, 0, 2], matrix[c, 1, 2]
        skew = matrix[c, 0, 1]
        k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
        for j in range(points_world_mm.shape[0]):
            x, y, z = normalised_in_camera(extrinsics, c, points_world_mm[j, 0],
                                           points_world_mm[j, 1], points_world_mm[j, 2])
            if not z > 0:
                out[c, j, 0] = np.nan
                out[c, j, 1] = np.nan
                continue
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            out[c, j, 0] = fx * xd + skew * yd + cx
            out[c, j, 1] = fy * yd + cy


@njit(cache=True, error_model="numpy")
def normalised_in_camera(extrinsics, c, X, Y, Z):
    """Ideal normalised (x, y) of a world point in camera c and its depth z [mm]."""
    xc = extrinsics[c, 0, 0] * X + extrinsics[c, 0, 1] * Y + extrinsics[c, 0, 2] * Z \
        + extrinsics[c, 0, 3]
    yc = extrinsics[c, 1, 0] * X + extrinsics[c, 1, 1] * Y + extrinsics[c, 1, 2] * Z \
        + extrinsics[c, 1, 3]
    z = extrinsics[c, 2, 0] * X + extrinsics[c, 2, 1] * Y + extrinsics[c, 2, 2] * Z \
        + extrinsics[c, 2, 3]
    return xc / z, yc / z, z


@njit(cache=True, error_model="numpy")
def claim_nearest(extrinsics, focal_px, obs, points_world_mm, gate_px, nearest, ok, claims):
    """Per camera and point (m, 3) [mm] the nearest observation (obs (n_cams, max_n, 2)
    normalised) of its projection, claimed when within gate_px (m,) [px] (undistorted
    pixels): nearest (n_cams, m) int64 <- its index (0 if none), ok (n_cams, m) bool <-
    claimed, claims (n_cams, max_n) int64 <- how many points claim each observation.
    A point behind the camera, NaN, or with a NaN gate claims nothing."""
    n_cams, n_max = obs.shape[0], obs.shape[1]
    for c in range(n_cams):
        for i in range(n_max):
            claims[c, i] = 0
        for j in range(points_world_mm.shape[0]):
            x, y, z = normalised_in_camera(extrinsics, c, points_world_mm[j, 0],
                                           points_world_mm[j, 1], points_world_mm[j, 2])
            best = np.inf
            arg = 0
            if z > 0:
                for i in range(n_max):
                    dx = x - obs[c, i, 0]
                    dy = y - obs[c, i, 1]
                    d2 = dx * dx + dy * dy
                    if d2 < best:  # NaN never is: the first nearest on ties
                        best = d2
                        arg = i
            g = gate_px[j] / focal_px[c]
            nearest[c, j] = arg
            ok[c, j] = best <= g * g
            if ok[c, j]:
                claims[c, arg] += 1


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


@njit(cache=True, error_model="numpy")
def gather_claims(obs, nearest, ok, normalised, taken):
    """normalised (n_cams, m, 2) <- each point's claimed observation (obs (n_cams, max_n,
    2)), NaN where it claims none; taken (n_cams, max_n) <- the observations claimed."""
    for c in range(obs.shape[0]):
        for i in range(obs.shape[1]):
            taken[c, i] = False
        for j in range(nearest.shape[1]):
            if ok[c, j]:
                normalised[c, j, 0] = obs[c, nearest[c, j], 0]
                normalised[c, j, 1] = obs[c, nearest[c, j], 1]
                taken[c, nearest[c, j]] = True
            else:
                normalised[c, j, 0] = np.nan
                normalised[c, j, 1] = np.nan


@njit(cache=True, error_model="numpy")
def track_markers(extrinsics, focal_px, normalised, matched, expected_world_mm, gate_mm,
                  iterations, max_view_error_px, points, reproj, n_views, flags, used, err,
                  accepted, consistency_px):
    """The tracker's per-set measurement of m markers from their claimed observations
    (normalised (n_cams, m, 2), NaN = none; matched (n_cams, m) bool): triangulate_start
    from the expectations (m, 3) [mm], accepted (m,) <- within gate_mm (m,) [mm] of the
    expectation; points (m, 3) [mm] and reproj (m,) [px] <- the accepted ones (NaN else),
    n_views (m,) <- the triangulation's, flags (m,) uint8 <- MARKER_TWO_VIEWS (accepted from
    two views), MARKER_VIEW_REJECTED (accepted with fewer views than claimed),
    MARKER_FEW_VIEWS (fewer than two claimed); used, err as triangulate_start's."""
    m = normalised.shape[1]
    X = np.empty((m, 3))
    rms = np.empty(m)
    triangulate_start(extrinsics, focal_px, normalised, expected_world_mm, iterations,
                      max_view_error_px, 2, X, rms, n_views, used, err, consistency_px)
    for j in range(m):
        d0 = X[j, 0] - expected_world_mm[j, 0]
        d1 = X[j, 1] - expected_world_mm[j, 1]
        d2 = X[j, 2] - expected_world_mm[j, 2]
        ok = d0 * d0 + d1 * d1 + d2 * d2 <= gate_mm[j] ** 2  # NaN -> False
        accepted[j] = ok
        n_matched = 0
        for c in range(normalised.shape[0]):
            n_matched += matched[c, j]
        f = 0
        if ok:
            points[j, 0], points[j, 1], points[j, 2] = X[j, 0], X[j, 1], X[j, 2]
            reproj[j] = rms[j]
            if n_views[j] == 2:
                f |= MARKER_TWO_VIEWS
            if n_views[j] < n_matched:
                f |= MARKER_VIEW_REJECTED
        else:
            points[j, 0], points[j, 1], points[j, 2] = np.nan, np.nan, np.nan
            reproj[j] = np.nan
        if n_matched < 2:
            f |= MARKER_FEW_VIEWS
        flags[j] = f
