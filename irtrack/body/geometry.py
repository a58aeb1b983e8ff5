"""Rigid-body geometry: Euler angles of F_B and least-squares rigid fits.

Euler convention (Sun et al. 2022, Sec. II: F_C -> F_B is a translation r_BC
then rotations in pitch, roll, yaw):

    R_world_from_body = R_y(theta) @ R_x(phi) @ R_z(psi)
    p_world = R_world_from_body @ p_body + r_BC

i.e. intrinsic rotations: pitch theta about the spanwise y axis, then roll phi
about the new chordwise x axis, then yaw psi about the new z axis. Angles in
radians; theta in (-pi/2, pi/2) is unique away from gimbal lock (phi = +-pi/2).
"""

from __future__ import annotations

import numpy as np

from irtrack.records.errors import ShapeError


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_euler(theta: float, phi: float, psi: float) -> np.ndarray:
    """Pitch, roll, yaw [rad] -> (3, 3) R_world_from_body = R_y(theta) R_x(phi) R_z(psi)."""
    return rot_y(theta) @ rot_x(phi) @ rot_z(psi)


def euler_from_rotation(R_world_from_body: np.ndarray) -> tuple[float, float, float]:
    """(3, 3) R_world_from_body -> (theta, phi, psi) [rad], inverse of rotation_from_euler.

    With R = R_y(t) R_x(f) R_z(p): R[1, 2] = -sin f, R[0, 2] = sin t cos f,
    R[2, 2] = cos t cos f, R[1, 0] = cos f sin p, R[1, 1] = cos f cos p.
    """
    R = np.asarray(R_world_from_body, dtype=np.float64)
    phi = float(np.arcsin(np.clip(-R[1, 2], -1.0, 1.0)))
    theta = float(np.arctan2(R[0, 2], R[2, 2]))
    psi = float(np.arctan2(R[1, 0], R[1, 1]))
    return theta, phi, psi


def kabsch(a: np.ndarray, b: np.ndarray,
           weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """R (3, 3), det +1, and t (3,) minimising sum_i w_i |R a_i + t - b_i|^2.

    a, b: finite (n, 3) arrays, n >= 3 non-collinear; weights: (n,) > 0 or None (equal).
    Batched: a, b (..., n, 3) (no weights) give R (..., 3, 3) and t (..., 3), one fit per
    leading index. The unchecked core of `rigid_fit`, for per-frame paths that checked
    their input.
    """
    if weights is None:
        ca, cb = a.mean(axis=-2), b.mean(axis=-2)
        H = np.swapaxes(a - ca[..., None, :], -1, -2) @ (b - cb[..., None, :])
    else:
        w = weights / weights.sum()
        ca, cb = w @ a, w @ b
        H = (a - ca).T @ ((b - cb) * w[:, None])
    # H = U S V^T; R = V U^T, with the last axis flipped if that is a reflection
    U, _, Vt = np.linalg.svd(H)
    Ut, V = np.swapaxes(U, -1, -2), np.swapaxes(Vt, -1, -2)
    flip = np.linalg.det(V @ Ut) < 0
    if H.ndim == 2:
        if flip:
            Vt[2] *= -1.0
        R = Vt.T @ U.T
        return R, cb - R @ ca
    Vt[..., 2, :] *= np.where(flip, -1.0, 1.0)[..., None]
    R = np.swapaxes(Vt, -1, -2) @ Ut
    return R, cb - (R @ ca[..., None])[..., 0]


def rigid_fit(
    points_from: np.ndarray, points_to: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid transform (Kabsch/Umeyama without scale), checked.

    Finds R (3, 3), det +1, and t (3,) minimising sum_i w_i |R a_i + t - b_i|^2 for
    a = points_from (n, 3), b = points_to (n, 3), n >= 3 non-collinear points.
    Rows with NaN (or weight <= 0) are ignored.
    """
    a = np.asarray(points_from, dtype=np.float64)
    b = np.asarray(points_to, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise ShapeError(f"rigid_fit: expected two (n, 3) arrays, found {a.shape} and {b.shape}")
    w = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=np.float64)
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1) & (w > 0)
    if ok.sum() < 3:
        raise ShapeError(f"rigid_fit: need >= 3 finite point pairs, found {int(ok.sum())}")
    return kabsch(a[ok], b[ok], None if weights is None else w[ok])
