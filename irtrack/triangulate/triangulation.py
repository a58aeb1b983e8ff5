"""n-view triangulation: batched DLT, Gauss-Newton refinement, bad-view rejection.

Sun et al. 2022, Sec. III: minimise E = sum_k ||x_k - x_hat_k||^2 over the n >= 2
views that see a point, solved linearly by DLT (SVD) and optionally refined.

Array convention (as aniposelib's): observations are `(n_cams, n_points, 2)`,
NaN where a camera does not see the point. Normalised coordinates are the ideal
(undistorted) x/z, y/z of the camera frame; pixels are distorted OpenCV (u, v).
Everything is vectorised over points; the only Python loops run over the (few)
rejection rounds and Gauss-Newton iterations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irtrack.records.errors import ShapeError
from irtrack.records.rig import RigArrays
from irtrack.triangulate.kernels import triangulate_start


def _check_observations(normalised: np.ndarray, n_cams: int) -> np.ndarray:
    normalised = np.asarray(normalised, dtype=np.float64)
    if normalised.ndim != 3 or normalised.shape[0] != n_cams or normalised.shape[2] != 2:
        raise ShapeError(
            f"observations: expected shape ({n_cams}, n_points, 2) but found {normalised.shape}"
        )
    return normalised


def dlt_svd(normalised: np.ndarray, extrinsics: np.ndarray) -> np.ndarray:
    """The homogeneous n-view DLT, solved by SVD, batched over points.

    For every view k that sees point j (rows of NaN are left out):
        x_k P_k[2] - P_k[0] = 0,  y_k P_k[2] - P_k[1] = 0
    with P_k = [R | t] (normalised coordinates, so K is already removed); the point
    is the right singular vector of the smallest singular value. The same system
    as aniposelib's `triangulate_simple`.

    Args:
        normalised: (n_cams, n, 2) ideal normalised coordinates, NaN where unseen.
        extrinsics: (n_cams, 3, 4) [R | t] [mm].
    Returns:
        (n, 3) world points [mm]; NaN where fewer than 2 views see the point.
    """
    normalised = _check_observations(normalised, len(extrinsics))
    seen = np.all(np.isfinite(normalised), axis=-1)  # (C, n)
    obs = np.where(seen[..., None], normalised, 0.0)
    P = extrinsics
    # rows (n, C, 2, 4); unseen views become zero rows, which leave the SVD unchanged
    rows = obs.transpose(1, 0, 2)[..., None] * P[None, :, 2:3, :] - P[None, :, :2, :]
    rows *= seen.T[:, :, None, None]
    A = rows.reshape(rows.shape[0], -1, 4)
    out = np.full((A.shape[0], 3), np.nan)
    ok = seen.sum(axis=0) >= 2
    if np.any(ok):
        _, _, vh = np.linalg.svd(A[ok])
        h = vh[:, -1, :]
        out[ok] = h[:, :3] / h[:, 3:4]
    return out


def dlt_rows(normalised: np.ndarray, extrinsics: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """The DLT rows of every point: (n, n_cams, 2, 4), zero where a view is not used.

    Row pair of view k: x_k P_k[2] - P_k[0], y_k P_k[2] - P_k[1]; their product with
    the homogeneous point is the residual (x_k - x_hat_k) z_k in normalised units.
    """
    obs = np.where(seen[..., None], normalised, 0.0).transpose(1, 0, 2)  # (n, C, 2)
    P = extrinsics[None]
    rows = obs[..., None] * P[:, :, 2:3, :] - P[:, :, :2, :]
    rows *= seen.T[:, :, None, None]
    return rows


def solve_rows(
    rows: np.ndarray, weights: np.ndarray | None = None, solvable: np.ndarray | None = None
) -> np.ndarray:
    """Inhomogeneous least-squares solution (X_4 = 1) of weighted DLT rows.

    Args:
        rows: (n, n_cams, 2, 4) from `dlt_rows`.
        weights: (n, n_cams) per-view row weights, or None.
        solvable: (n,) bool, points with >= 2 views; None = all.
    Returns:
        (n, 3) points [mm]; NaN where not solvable.
    """
    if weights is not None:
        rows = rows * weights[:, :, None, None]
    A = rows.reshape(rows.shape[0], -1, 4)
    AtA = A.transpose(0, 2, 1) @ A  # (n, 4, 4)
    M = AtA[:, :3, :3]
    b = -AtA[:, :3, 3:4]
    if solvable is None or solvable.all():
        return np.linalg.solve(M, b)[..., 0]
    M[~solvable] = np.eye(3)
    out = np.linalg.solve(M, b)[..., 0]
    out[~solvable] = np.nan
    return out


def dlt_linear(normalised: np.ndarray, extrinsics: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """The same DLT rows as `dlt_svd`, solved inhomogeneously (X_4 = 1) by 3x3 normal
    equations (cheaper than the SVD on small batches); differs from
    `dlt_svd` only by the algebraic normalisation (both are the linear start that
    `refine` improves).

    Args:
        normalised: (n_cams, n, 2) observations (values where `seen` is False ignored).
        extrinsics: (n_cams, 3, 4).
        seen: (n_cams, n) bool, the views to use.
    Returns:
        (n, 3) world points [mm]; NaN where fewer than 2 views are used.
    """
    return solve_rows(dlt_rows(normalised, extrinsics, seen), None, seen.sum(axis=0) >= 2)


def depths_mm(points_world_mm: np.ndarray, extrinsics: np.ndarray) -> np.ndarray:
    """(n, 3) world points -> (n, n_cams) depth z in each camera frame [mm]."""
    return points_world_mm @ extrinsics[:, 2, :3].T + extrinsics[:, 2, 3]


def normal_matrices(x: np.ndarray, y: np.ndarray, w2: np.ndarray, basis: np.ndarray):
    """(C, n) observations (0 where unused) and squared weights (0 = unused; a bool
    mask means weight 1) -> (n, 4, 4) weighted DLT normal matrices A^T A."""
    w2 = w2.astype(np.float64, copy=False)
    coef = np.concatenate([w2 * (x * x + y * y), -w2 * x, -w2 * y, w2])  # (4C, n)
    return (coef.T @ basis).reshape(-1, 4, 4)


def solve_normal(AtA: np.ndarray, solvable: np.ndarray | None = None) -> np.ndarray:
    """Inhomogeneous solution (X_4 = 1) of (n, 4, 4) normal matrices -> (n, 3) [mm];
    NaN where not `solvable` (< 2 views)."""
    M = AtA[:, :3, :3]
    b = -AtA[:, :3, 3:4]
    if solvable is None or solvable.all():
        return np.linalg.solve(M, b)[..., 0]
    M = M.copy()
    M[~solvable] = np.eye(3)
    out = np.linalg.solve(M, b)[..., 0]
    out[~solvable] = np.nan
    return out


def refine(
    points_world_mm: np.ndarray,
    normalised: np.ndarray,
    extrinsics: np.ndarray,
    seen: np.ndarray,
    weights: np.ndarray | None = None,
    iterations: int = 2,
) -> np.ndarray:
    """Gauss-Newton on the reprojection error in normalised coordinates, batched.

    Minimises sum_k w_k^2 ||x_k - pi(R_k X + t_k)||^2 per point; with w_k the focal
    length [px] this is the reprojection error in undistorted pixels. Starts from
    the DLT, already within a fraction of the noise, so two steps converge.

    Args:
        points_world_mm: (n, 3) start.
        normalised: (n_cams, n, 2) observations.
        extrinsics: (n_cams, 3, 4).
        seen: (n_cams, n) bool, views to use (points with < 2 are left as they are).
        weights: (n_cams,) per-view weights (e.g. focal_px); None = 1.
        iterations: Gauss-Newton steps.
    Returns:
        (n, 3) refined world points [mm].
    """
    X = points_world_mm.copy()
    ok = (seen.sum(axis=0) >= 2) & np.all(np.isfinite(X), axis=1)
    if not np.any(ok):
        return X
    n_cams = len(extrinsics)
    R = extrinsics[:, :3, :3]
    RT = R.transpose(0, 2, 1)
    t = extrinsics[:, None, :, 3]
    w = np.ones(n_cams) if weights is None else np.asarray(weights, dtype=np.float64)
    wmask = (seen * w[:, None])[..., None]  # (C, n, 1)
    obs = np.where(seen[..., None], normalised, 0.0)
    for _ in range(iterations):
        xc = np.nan_to_num(X) @ RT + t  # (C, n, 3)
        inv_z = 1.0 / np.where(xc[..., 2:3] > 0, xc[..., 2:3], np.inf)
        proj = xc[..., :2] * inv_z
        r = (obs - proj) * wmask  # (C, n, 2)
        # d proj / d X = (R[:2] - proj R[2]) / z, weighted: (C, n, 2, 3)
        J = (R[:, None, :2, :] - proj[..., None] * R[:, None, 2:3, :]) * (inv_z * wmask)[..., None]
        Jn = J.transpose(1, 0, 2, 3).reshape(-1, 2 * n_cams, 3)
        rn = r.transpose(1, 0, 2).reshape(-1, 2 * n_cams, 1)
        Jt = Jn.transpose(0, 2, 1)
        JtJ = Jt @ Jn
        Jtr = Jt @ rn
        JtJ[~ok] = np.eye(3)
        Jtr[~ok] = 0.0
        X = X + np.linalg.solve(JtJ, Jtr)[..., 0]
    return X


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Result of `triangulate` for n points.

    Attributes:
        points_world_mm: (n, 3) [mm]; NaN where fewer than `min_views` views agree.
        reproj_px: (n,) RMS reprojection error over the used views [px]; NaN if none.
        n_views: (n,) int, views used.
        used: (n_cams, n) bool, the views used per point.
        view_error_px: (n_cams, n) reprojection error per view [px]; NaN where unseen.
    """

    points_world_mm: np.ndarray
    reproj_px: np.ndarray
    n_views: np.ndarray
    used: np.ndarray
    view_error_px: np.ndarray


def reprojection_px(
    rig: RigArrays, points_world_mm: np.ndarray, normalised: np.ndarray
) -> np.ndarray:
    """Reprojection error in undistorted pixels: (n, 3) points and (n_cams, n, 2)
    normalised observations -> (n_cams, n) focal_px * |x_k - pi_k(X)| [px]; NaN where
    unseen. Equals the distorted-pixel error to the local distortion scale (< 1 %)."""
    xc = rig.to_camera(points_world_mm)
    z = xc[..., 2]
    z = np.where(z > 0, z, np.nan)
    dx = xc[..., 0] / z - normalised[..., 0]
    dy = xc[..., 1] / z - normalised[..., 1]
    return np.sqrt(dx * dx + dy * dy) * rig.focal_px[:, None]


def _solve(rig, normalised, seen, method, iterations, start=None):
    x = np.where(seen, normalised[..., 0], 0.0)
    y = np.where(seen, normalised[..., 1], 0.0)
    solvable = seen.sum(axis=0) >= 2
    if start is None:
        X = solve_normal(normal_matrices(x, y, seen, rig.normal_basis), solvable)
    else:
        X = start.copy()
        bad = np.isnan(X[:, 0])
        if bad.any():
            X[bad] = solve_normal(normal_matrices(x[:, bad], y[:, bad], seen[:, bad],
                                                  rig.normal_basis), solvable[bad])
    if method == "reweighted":
        for _ in range(iterations):
            z = depths_mm(X, rig.extrinsics).T  # (C, n)
            w2 = np.where(seen & (z > 0), rig.focal_px[:, None] ** 2 / (z * z), 0.0)
            X = solve_normal(normal_matrices(x, y, w2, rig.normal_basis), solvable)
    elif method == "gauss-newton" and iterations:
        X = refine(X, normalised, rig.extrinsics, seen, rig.focal_px, iterations)
    return X


METHODS = ("linear", "reweighted", "gauss-newton")


def triangulate(
    rig: RigArrays,
    normalised: np.ndarray,
    *,
    method: str = "reweighted",
    iterations: int = 2,
    max_view_error_px: float = 2.0,
    min_views: int = 2,
    start_world_mm: np.ndarray | None = None,
) -> Triangulation:
    """Triangulate n points from undistorted observations in all cameras.

    DLT over all views, refinement (`method`: "linear" = none, "reweighted" =
    iteratively reweighted DLT, "gauss-newton"), then bad-view rejection: while a
    point's worst view is off by more than `max_view_error_px` and more than
    `min_views` views remain, drop that view and re-solve (vectorised over the
    points that need it; at most n_cams - min_views rounds).

    Args:
        rig: stacked cameras.
        normalised: (n_cams, n, 2) ideal normalised observations (`rig.undistort`),
            NaN where unseen.
        method: refinement, one of METHODS.
        iterations: refinement steps.
        max_view_error_px: rejection threshold, undistorted pixels [px].
        min_views: fewer agreeing views give NaN.
        start_world_mm: (n, 3) start for the refinement instead of the DLT (a
            tracker's prediction); NaN rows start from the DLT.
    Returns:
        Triangulation; points with < min_views agreeing views are NaN, and their
        n_views counts the views that were available.
    """
    normalised = _check_observations(normalised, len(rig))
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, found {method!r}")
    min_views = max(int(min_views), 2)
    used = ~np.isnan(normalised[..., 0])
    n_avail = used.sum(axis=0)
    n_views = n_avail
    X = _solve(rig, normalised, used, method, iterations, start_world_mm)
    err = reprojection_px(rig, X, normalised)  # NaN where unseen
    err0 = np.where(used, err, 0.0)  # errors are >= 0: unseen views never the worst
    worst = err0.max(axis=0)
    for _ in range(len(rig) - min_views):
        bad = (worst > max_view_error_px) & (n_views > min_views)
        if not bad.any():
            break
        idx = np.flatnonzero(bad)
        drop = np.argmax(err0[:, idx], axis=0)
        used[drop, idx] = False
        sub_used = used[:, idx]
        Xs = _solve(rig, normalised[:, idx], sub_used, method, iterations)
        X[idx] = Xs
        e = reprojection_px(rig, Xs, normalised[:, idx])
        e[~sub_used] = np.nan
        err[:, idx] = e
        err0[:, idx] = np.where(sub_used, e, 0.0)
        worst[idx] = err0[:, idx].max(axis=0)
        n_views = used.sum(axis=0)
    failed = (n_views < min_views) | ~(worst <= max_view_error_px)
    rms = np.sqrt((err0 * err0).sum(axis=0) / np.maximum(n_views, 1))
    if failed.any():
        X[failed] = np.nan
        rms[failed] = np.nan
        n_views = np.where(failed, n_avail, n_views)
        used &= ~failed
    return Triangulation(X, rms, n_views, used, err)


def triangulate_from(rig: RigArrays, normalised: np.ndarray, start_world_mm: np.ndarray, *,
                     iterations: int = 2, max_view_error_px: float = 2.0,
                     min_views: int = 2, consistency_px=None) -> Triangulation:
    """`triangulate(rig, normalised, method="reweighted", start_world_mm=...)` in compiled
    code (kernels.triangulate_start, per point; the same results to ~1e-12 mm): the
    tracker's triangulation, every set, from its predictions.

    Args:
        normalised: (n_cams, m, 2) ideal normalised observations, NaN where unseen.
        start_world_mm: (m, 3) start of the reweighted DLT [mm]; NaN rows start from the
            plain DLT.
        consistency_px: None (off), or (n_cams,) (or one) view-consistency thresholds
            [px] (triangulate.kernels.consistent_views).
    """
    normalised = _check_observations(normalised, len(rig))
    m = normalised.shape[1]
    start = np.ascontiguousarray(start_world_mm, dtype=np.float64)
    if start.shape != (m, 3):
        raise ShapeError(f"start_world_mm: expected shape ({m}, 3) but found {start.shape}")
    points, rms, n_views = np.empty((m, 3)), np.empty(m), np.empty(m, np.int64)
    used, err = np.empty((len(rig), m), bool), np.empty((len(rig), m))
    consistency = np.zeros(len(rig)) if consistency_px is None else np.broadcast_to(
        np.asarray(consistency_px, dtype=np.float64), (len(rig),)).copy()
    triangulate_start(rig.extrinsics, rig.focal_px, normalised, start, int(iterations),
                      float(max_view_error_px), max(int(min_views), 2), points, rms, n_views,
                      used, err, consistency)
    return Triangulation(points, rms, n_views, used, err)
