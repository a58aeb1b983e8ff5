"""3-D points of calibration sightings under a RigState: DLT on undistorted
normalised rays, then a few Gauss-Newton steps on the pixel reprojection error.

Arrays: uv_px (n_cams, n, 2) pixels, NaN where a camera did not see the point;
result (n, 3) world points, NaN where fewer than 2 cameras saw the point.
"""

from __future__ import annotations

import numpy as np

from calibration.model import RigState, project
from irtrack.records.camera import undistort_normalised
from irtrack.triangulate.triangulation import dlt_svd


def normalised_rays(state: RigState, uv_px: np.ndarray) -> np.ndarray:
    """(n_cams, ..., 2) pixels -> (n_cams, ..., 2) undistorted normalised coordinates."""
    out = np.empty_like(uv_px, dtype=np.float64)
    for c in range(uv_px.shape[0]):
        y = (uv_px[c, ..., 1] - state.pp[c, 1]) / (state.f[c] * state.aspect[c])
        x = (uv_px[c, ..., 0] - state.pp[c, 0]) / state.f[c]
        out[c] = undistort_normalised(np.stack([x, y], axis=-1), state.dist[c])
    return out


def dlt(R: np.ndarray, t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Linear triangulation from normalised coordinates (irtrack's n-view DLT).

    Args:
        R: (n_cams, 3, 3), t: (n_cams, 3) world -> camera.
        xy: (n_cams, n, 2) undistorted normalised coordinates, NaN where unseen.

    Returns:
        (n, 3) points; NaN where fewer than 2 cameras saw the point.
    """
    return dlt_svd(xy, np.concatenate([R, t[:, :, None]], axis=2))


def triangulate_sightings(state: RigState, uv_px: np.ndarray,
                          refine_iterations: int = 3) -> np.ndarray:
    """(n_cams, n, 2) pixels -> (n, 3) world points (DLT + Gauss-Newton on pixels)."""
    uv_px = np.asarray(uv_px, dtype=np.float64)
    points = dlt(state.R, state.t, normalised_rays(state, uv_px))
    C, n = uv_px.shape[:2]
    cam, idx = np.nonzero(np.isfinite(uv_px).all(-1) & np.isfinite(points)[None, :, 0])
    for _ in range(refine_iterations):
        if len(idx) == 0:
            break
        uv_hat, _, Jp = project(state, cam, points[idx], jacobians=True)
        r = uv_hat - uv_px[cam, idx]
        ok = np.isfinite(r).all(-1)
        H = np.zeros((n, 3, 3))
        g = np.zeros((n, 3))
        np.add.at(H, idx[ok], np.einsum("nki,nkj->nij", Jp[ok], Jp[ok]))
        np.add.at(g, idx[ok], np.einsum("nki,nk->ni", Jp[ok], r[ok]))
        good = np.abs(np.linalg.det(H)) > 1e-300
        step = np.zeros((n, 3))
        step[good] = np.linalg.solve(H[good], -g[good][..., None])[..., 0]
        points = points + step
    return points


def robust_triangulate_sightings(state: RigState, uv_px: np.ndarray,
                                 threshold_px: float) -> np.ndarray:
    """Triangulation that ignores bad views: (n_cams, n, 2) pixels -> (n, 3).

    Every camera pair proposes a point (two-view DLT); the proposal that the most
    cameras agree with (reprojection error < threshold_px; ties: smaller summed
    error) wins, and the point is re-triangulated from the cameras that agree.
    NaN where no pair has both views.
    """
    uv_px = np.asarray(uv_px, dtype=np.float64)
    C, n = uv_px.shape[:2]
    seen = np.isfinite(uv_px).all(-1)
    xy = normalised_rays(state, uv_px)
    best_count = np.zeros(n)
    best_cost = np.full(n, np.inf)
    best_agree = np.zeros((C, n), dtype=bool)
    cams = np.arange(C)
    for a in range(C):
        for b in range(a + 1, C):
            both = np.flatnonzero(seen[a] & seen[b])
            if len(both) == 0:
                continue
            X = dlt(state.R[[a, b]], state.t[[a, b]], xy[[a, b]][:, both])
            cam = np.repeat(cams, len(both))
            uv_hat = project(state, cam, np.tile(X, (C, 1))).reshape(C, len(both), 2)
            err = np.linalg.norm(uv_hat - uv_px[:, both], axis=-1)
            agree = np.isfinite(err) & (err < threshold_px)
            count = agree.sum(0)
            cost = np.where(agree, err, threshold_px).sum(0)
            better = (count > best_count[both]) | ((count == best_count[both])
                                                    & (cost < best_cost[both]))
            idx = both[better]
            best_count[idx] = count[better]
            best_cost[idx] = cost[better]
            best_agree[:, idx] = agree[:, better]
    use = np.where(best_agree & (best_count >= 2)[None], uv_px.transpose(2, 0, 1), np.nan)
    points = triangulate_sightings(state, use.transpose(1, 2, 0))
    fallback = ~np.isfinite(points).all(1) & (seen.sum(0) >= 2)
    if fallback.any():  # no two cameras agree: keep the all-view point (its views are outliers)
        points[fallback] = triangulate_sightings(state, uv_px[:, fallback])
    return points
