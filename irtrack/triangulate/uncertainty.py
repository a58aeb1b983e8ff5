"""Uncertainty of triangulated points: the covariance of each 3-D point from its views.

A point X solved by least squares over its views (reprojection error in undistorted pixels,
the same per-axis noise sigma in every view) has the covariance

    Sigma_X = sigma^2 (sum_k J_k^T J_k)^-1,   J_k = f_k (R_k0 - u_k R_k2, R_k1 - v_k R_k2) / z_k,

J_k (2, 3) the pixel Jacobian of view k at X (x_k = R_k X + t_k, u_k, v_k = x_k0 / z_k,
x_k1 / z_k, z_k = x_k2; distortion's local scale, < 1 %, left out). sigma is measured, not
assumed: the residuals of the frame set's points pooled over their degrees of freedom,
sigma^2 = sum_i sum_k |r_ik|^2 / sum_i (2 n_i - 3) (n_i views, 3 coordinates each; a point of
2 views leaves 1). It carries the centroid noise and whatever else moves the views apart (a
calibration error shows in the residuals too), not a calibration error common to all views.
"""

from __future__ import annotations

import numpy as np


def pooled_sigma_px(reproj_px: np.ndarray, n_views: np.ndarray) -> float:
    """Per-axis pixel noise [px] from (n,) per-point RMS reprojection errors (over views, of
    the 2-D error) of points with (n,) views; NaN when no point has 2 views."""
    ok = np.isfinite(reproj_px) & (n_views >= 2)
    dof = float(np.sum(2 * n_views[ok] - 3))
    if dof <= 0:
        return float("nan")
    return float(np.sqrt(np.sum(n_views[ok] * reproj_px[ok] ** 2) / dof))


def point_covariances(extrinsics: np.ndarray, focal_px: np.ndarray, points_mm: np.ndarray,
                      views: np.ndarray, sigma_px: float) -> np.ndarray:
    """(n, 3, 3) covariance [mm^2] of each point (module docstring); NaN where a point has
    fewer than 2 views or is not finite.

    Args:
        extrinsics: (C, 3, 4) [R | t] world -> camera [mm].
        focal_px: (C,) focal lengths [px].
        points_mm: (n, 3) world points [mm].
        views: (C, n) bool, the views each point was solved from.
        sigma_px: per-axis pixel noise [px].
    """
    R, t = extrinsics[:, :, :3], extrinsics[:, :, 3]
    X = np.nan_to_num(points_mm)
    xc = np.einsum("cij,nj->cni", R, X) + t[:, None, :]  # (C, n, 3)
    z = np.where(xc[..., 2] > 0, xc[..., 2], np.nan)
    u, v = xc[..., 0] / z, xc[..., 1] / z
    scale = (focal_px[:, None] / z)[..., None]  # (C, n, 1)
    Ju = scale * (R[:, None, 0, :] - u[..., None] * R[:, None, 2, :])  # (C, n, 3)
    Jv = scale * (R[:, None, 1, :] - v[..., None] * R[:, None, 2, :])
    w = (views & np.isfinite(z)).astype(np.float64)[..., None, None]
    info = np.sum(w * (Ju[..., :, None] * Ju[..., None, :] + Jv[..., :, None] * Jv[..., None, :]),
                  axis=0)  # (n, 3, 3)
    out = np.full((len(X), 3, 3), np.nan)
    ok = (w[..., 0, 0].sum(0) >= 2) & np.all(np.isfinite(points_mm), axis=1)
    if ok.any():
        out[ok] = sigma_px ** 2 * np.linalg.inv(info[ok])
    return out
