"""Uncertainty of a bundle adjustment: the covariance of the camera parameters (with the
parameters the model holds considered, and the residuals' variance factor), the leverage of
each observation, and the gauge the figures are given in.

Covariance. With the reprojection residuals weighted by (sigma_ref / sigma_camera)^2
and the wand / target terms in units of sigma_ref x their sigma (calibration.bundle),
the covariance of the free camera parameters is

    Sigma = sigma_ref^2 (J^T W J)^-1, camera block = sigma_ref^2 S^-1,

S = U - W V^-1 W^T the reduced camera system (the points eliminated by the Schur
complement, so their uncertainty is carried into the cameras' block exactly).

Parameters the model holds. Model selection (calibration.model_selection) holds a candidate
group (the principal point at the image centre, k2, p1, p2 at 0) when the data do not call
for it; the held value is a guess, and its error moves the poses as the noise does. The
covariance therefore carries the held candidates as "considered" parameters: computed with
them free, their own rows then zeroed (they are reported fixed), so that the others carry
their uncertainty, Sigma = Sigma_model + K Sigma_held K^T. Without it the intervals of a
selected model are too narrow (20 rendered rigs: the truth inside the 95 % intervals of the
centres 89 %, of the rotations 88 %; RMS error/std 1.22 / 1.30; benchmarks/
calibration_coverage.py). A model forced by the user (--model) is taken as exact.

Scale. The weights are the noise floors (neighbouring residuals, calibration.residuals),
which leave out what the model does not explain; the covariance is then multiplied by the a
posteriori variance factor, the residuals' mean square over what the noise floors alone
would leave (calibration.residuals.variance_factor; 1.0-1.1 on rendered frames).

Gauge. The solve fixes the gauge camera's pose (and the wand the scale): its own
pose has no variance and the others' is relative to it, which depends on an
arbitrary choice. The figures are given in the datum of the comparison any user
makes, all camera centres aligned to a reference by a rigid (similarity without
a wand) transform: the S-transformation

    Sigma' = T Sigma T^T, T = I - G (B G)^-1 B,

G (n, k) the change of every camera parameter under the k infinitesimal gauge
motions (world rotation, translation, scale), B (k, n) the conditions of the
datum (no net rotation, translation, scale of the centres, as a least-squares
alignment leaves them). Intrinsics are invariant (their rows of G are zero). A
surveyed target fixes the datum itself and needs no transformation.

Leverage h_i (the diagonal of the hat matrix, per axis) says how much of an
observation's noise the fit absorbs: E[r_i^2] = sigma^2 (1 - h_i) per axis; a
point seen by 2 cameras absorbs 3 of their 4 coordinates. The residual RMS at the
noise floor is therefore below the noise, and the noise estimates divide by it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.bundle import Linearisation, schur
from calibration.model import INDEX, N_CAMERA_PARAMETERS, RigState, skew
from irtrack.records.errors import CalibrationError

P = N_CAMERA_PARAMETERS


@dataclass(frozen=True, eq=False)
class Uncertainty:
    """Covariance of the camera parameters and the leverage of the observations.

    cov: (n_cams * 13, n_cams * 13) in the layout of calibration.model (rotation
        increments [rad], translations [scene units], f, cx, cy [px], k1, k2, p1, p2),
        zero rows for fixed parameters, in the datum named by `gauge`.
    leverage: (n,) per-axis leverage of every observation (0 for those not used).
    center_cov: (n_cams, 3, 3) covariance of each optical centre [scene units^2].
    variance_factor: the a posteriori variance factor cov and center_cov carry (`scaled`).
    """

    cov: np.ndarray
    leverage: np.ndarray
    center_cov: np.ndarray
    gauge: str
    variance_factor: float = 1.0

    def std(self, camera: int, name: str) -> float | None:
        """Standard deviation of one intrinsic of one camera (None when fixed)."""
        k = camera * P + INDEX[name]
        v = self.cov[k, k]
        return float(np.sqrt(v)) if v > 0 else None

    def rotation_std_deg(self, camera: int) -> np.ndarray:
        """(3,) standard deviations of the rotation increments about the world axes [deg]."""
        block = self.cov[camera * P:camera * P + 3, camera * P:camera * P + 3]
        return np.rad2deg(np.sqrt(np.clip(np.diag(block), 0.0, None)))


def _center_jacobian(state: RigState, c: int) -> np.ndarray:
    """(3, 13) d centre / d camera step: c = -R^T t, R' = exp([w]x) R, t' = t + dt."""
    J = np.zeros((3, P))
    J[:, 0:3] = -state.R[c].T @ skew(state.t[c])
    J[:, 3:6] = -state.R[c].T
    return J


def _gauge_motions(state: RigState, scale: bool) -> np.ndarray:
    """(C P, k) change of every camera parameter under unit world rotations about x, y,
    z, translations along x, y, z (and a scale change): X' = X + w x X + tau (+ s X)."""
    C = len(state.names)
    k = 7 if scale else 6
    G = np.zeros((C * P, k))
    for c in range(C):
        o = c * P
        # x_cam = R X + t = R' X' + t' with R' = R (I - [w]x) = exp([-R w]x) R, t' = t - R tau,
        # and under a scale change t' = (1 + s) t (camera coordinates scale with the world)
        G[o:o + 3, 0:3] = -state.R[c]
        G[o + 3:o + 6, 3:6] = -state.R[c]
        if scale:
            G[o + 3:o + 6, 6] = state.t[c]
    return G


def aligned_datum(state: RigState, cov: np.ndarray, scale: bool) -> np.ndarray:
    """The covariance in the datum of the centres aligned by a rigid (scale: similarity)
    fit: the S-transformation Sigma' = T Sigma T^T (module docstring)."""
    C = len(state.names)
    G = _gauge_motions(state, scale)
    A = np.zeros((3 * C, C * P))  # centres from camera parameters
    for c in range(C):
        A[3 * c:3 * c + 3, c * P:(c + 1) * P] = _center_jacobian(state, c)
    centers = state.centers - state.centers.mean(0)
    # centre motions of the datum conditions: translation, rotation (w x c), scale (c)
    H = np.zeros((3 * C, G.shape[1]))
    for c in range(C):
        H[3 * c:3 * c + 3, 0:3] = -skew(centers[c])
        H[3 * c:3 * c + 3, 3:6] = np.eye(3)
        if scale:
            H[3 * c:3 * c + 3, 6] = centers[c]
    B = H.T @ A
    BG = B @ G
    if np.linalg.cond(BG) > 1e12:
        raise CalibrationError("the camera centres are too close to define a datum for the"
                               " uncertainties; a rig needs cameras at different places")
    T = np.eye(C * P) - G @ np.linalg.solve(BG, B)
    return T @ cov @ T.T


def camera_covariance(lin: Linearisation, free: np.ndarray, pixel_sigma: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(C P, C P) covariance of the free camera parameters in the solve's own gauge,
    S^-1 of the free parameters, and the point blocks V^-1 and W of the Schur step
    (None when the points are fixed)."""
    idx = np.flatnonzero(free.reshape(-1))
    U = lin.U[np.ix_(idx, idx)]
    if lin.points_fixed:
        S, Vinv, Wf = U, None, None
    else:
        S, _, Vinv, Wf = schur(U, lin.W, lin.V, lin.g_cam[idx], lin.g_point, idx)
    scale = 1.0 / np.sqrt(np.maximum(np.diag(S), 1e-300))
    S_inv = scale[:, None] * np.linalg.pinv(S * scale[:, None] * scale[None, :],
                                            rcond=1e-13, hermitian=True) * scale[None, :]
    cov = np.zeros((lin.U.shape[0],) * 2)
    cov[np.ix_(idx, idx)] = pixel_sigma ** 2 * S_inv
    return cov, S_inv, Vinv, Wf


def leverage(lin: Linearisation, obs_cam: np.ndarray, obs_frame: np.ndarray,
             obs_point: np.ndarray, free: np.ndarray, Vinv: np.ndarray | None,
             n_obs: int) -> np.ndarray:
    """(n_obs,) per-axis leverage of every observation (0 where not used).

    Point part exactly, w J_p [V^-1]_pp J_p^T per observation (wand and prior terms
    included in V); the camera part as its average over the camera's observations,
    (free parameters of the camera) / (2 x its observations), which has the exact
    sum (the trace of a hat matrix is the parameter count)."""
    sel = lin.sel
    h = np.zeros(n_obs)
    cam, frame, point = obs_cam[sel], obs_frame[sel], obs_point[sel]
    if Vinv is not None:
        rows = 3 * point[:, None] + np.arange(3)[None, :]
        block = Vinv[frame[:, None, None], rows[:, :, None], rows[:, None, :]]  # (k, 3, 3)
        Jp = lin.J_point
        hp = np.einsum("kai,kij,kaj->k", Jp, block, Jp) * lin.weight / 2.0
        h[sel] = hp
    counts = np.bincount(cam, minlength=free.shape[0]).astype(np.float64)
    per_cam = free.sum(1) / np.maximum(2.0 * counts, 1.0)
    h[sel] += per_cam[cam]
    return np.clip(h, 0.0, 0.999)


def uncertainty(state: RigState, lin: Linearisation, free: np.ndarray, pixel_sigma: float,
                obs, datum: str, consider: np.ndarray | None = None) -> Uncertainty:
    """Covariance, leverage and centre covariance of a solved state.

    Args:
        state: the solved cameras (the point of linearisation of `lin`).
        lin: its normal equations (bundle._Problem.linearise), honest weights.
        free: (C, 13) free parameters.
        pixel_sigma: the reference noise per axis [px] the weights were built on.
        obs: the Observations (for the leverage).
        datum: "rigid" / "similarity" (centres aligned, wand / no wand) or "target".
        consider: (C, 13) parameters held at a guess (not in the model) whose error the
            others carry (module docstring); None: the model is taken as exact.
    """
    _, _, Vinv, _ = camera_covariance(lin, free, pixel_sigma)
    held = np.zeros_like(free) if consider is None else consider & ~free
    cov = camera_covariance(lin, free | held, pixel_sigma)[0]
    k = np.flatnonzero(held.reshape(-1))
    cov[k, :] = 0.0
    cov[:, k] = 0.0
    if datum in ("rigid", "similarity"):
        cov = aligned_datum(state, cov, scale=datum == "similarity")
        gauge = ("all camera centres aligned by a " + ("rigid" if datum == "rigid" else
                                                        "similarity") + " transform")
    else:
        gauge = "the surveyed target"
    C = len(state.names)
    center_cov = np.zeros((C, 3, 3))
    for c in range(C):
        J = _center_jacobian(state, c)
        block = cov[c * P:(c + 1) * P, c * P:(c + 1) * P]
        center_cov[c] = J @ block @ J.T
    h = leverage(lin, obs.cam, obs.frame, obs.point, free, Vinv, len(obs))
    return Uncertainty(cov, h, center_cov, gauge)


def transformed(unc: Uncertainty, R_new_from_old: np.ndarray, scale: float) -> Uncertainty:
    """The centre covariances in a new world frame X_new = scale R X_old + t."""
    R = np.asarray(R_new_from_old, dtype=np.float64)
    center_cov = scale ** 2 * np.einsum("ij,cjk,lk->cil", R, unc.center_cov, R)
    return Uncertainty(unc.cov, unc.leverage, center_cov, unc.gauge, unc.variance_factor)


def scaled(unc: Uncertainty, factor: float) -> Uncertainty:
    """The covariances times the a posteriori variance factor (calibration.residuals.
    variance_factor): what the residuals measured, beyond the noise floors' weights."""
    return Uncertainty(unc.cov * factor, unc.leverage, unc.center_cov * factor, unc.gauge,
                       unc.variance_factor * factor)

