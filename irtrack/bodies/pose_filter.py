"""Constant-velocity filter of a rigid body's pose, and the pose covariance of a fit.

Position: state [x (3) mm, v (3) mm/s], white-noise acceleration of spectral density
q_pos [mm^2/s^3]:

    F = [[I, dt I], [0, I]],   Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]],   H = [I, 0].

Orientation, the same model on the error state [dtheta (3) rad, omega (3) rad/s] about the
current estimate R (world-frame rotation vectors, multiplicative error):

    predict: R <- exp(omega dt) R;  update: z = log(R_measured R^T), then R <- exp(dtheta) R
    and dtheta <- 0.

The Kalman steps are filterpy's pure `predict` / `update` (Joseph form); exp and log of
rotations are the Rodrigues maps of irtrack.records.camera.

Pose covariance of a rigid fit of k markers (body coordinates a_i, residuals r_i):
sigma^2 = max(sum |r_i|^2 / max(3k - 6, 1), floor^2); with l_i = R (a_i - mean a) the lever
arms in the world, cov(rotation) = sigma^2 (sum |l_i|^2 I - l_i l_i^T)^-1 [rad^2] and
cov(centroid) = sigma^2 / k I [mm^2], carried to the body origin by its lever arm.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from filterpy.kalman import predict, update

from irtrack.records.camera import rodrigues_from_rotation, rotation_from_rodrigues

I3 = np.eye(3)
H = np.hstack([I3, np.zeros((3, 3))])


@dataclass(frozen=True)
class PoseFilterConfig:
    """Process noise and start uncertainty.

    Attributes:
        accel_mm_s2: RMS acceleration over one second, sqrt(q_pos) [mm/s^1.5].
        angular_accel_rad_s2: sqrt(q_rot) [rad/s^1.5].
        start_speed_mm_s: SD of the unknown velocity when a track starts [mm/s].
        start_rate_rad_s: SD of the unknown angular rate when a track starts [rad/s].
        residual_floor_mm: the smallest marker noise a fit is credited with [mm].
    """

    accel_mm_s2: float = 3000.0
    angular_accel_rad_s2: float = 60.0
    start_speed_mm_s: float = 1000.0
    start_rate_rad_s: float = 6.0
    residual_floor_mm: float = 0.02


@lru_cache(maxsize=32)
def _cv(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """F (6, 6) and Q (6, 6) of the constant-velocity model over dt [s] (read only)."""
    F = np.kron(np.array([[1.0, dt], [0.0, 1.0]]), I3)
    Q = q * np.kron(np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]), I3)
    F.setflags(write=False)
    Q.setflags(write=False)
    return F, Q


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def pose_covariance(body_mm: np.ndarray, R: np.ndarray, residual_mm: np.ndarray,
                    floor_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(cov of the body origin (3, 3) [mm^2], cov of the rotation vector (3, 3) [rad^2]) of a
    fit of markers body_mm (k, 3) with residuals residual_mm (k, 3) (module docstring)."""
    k = len(body_mm)
    sigma2 = max(float(np.sum(residual_mm**2)) / max(3 * k - 6, 1), floor_mm**2)
    mean = body_mm.mean(axis=0)
    lever = (body_mm - mean) @ R.T
    J = np.sum(lever**2) * I3 - lever.T @ lever
    cov_rot = sigma2 * np.linalg.inv(J)  # J > 0: the markers are not collinear
    arm = _skew(R @ mean)  # origin = centroid - R mean: d origin = [R mean]x dtheta
    cov_origin = sigma2 / k * I3 + arm @ cov_rot @ arm.T
    return cov_origin, cov_rot


class PoseFilter:
    """One body's constant-velocity pose filter (module docstring).

    Attributes:
        x: (6,) position [mm] and velocity [mm/s]; P_x: (6, 6).
        R: (3, 3) R_world_from_body; e: (6,) rotation error [rad] and rate [rad/s]; P_r.
    """

    def __init__(self, config: PoseFilterConfig, t_mm: np.ndarray, R: np.ndarray,
                 cov_t: np.ndarray, cov_r: np.ndarray):
        c = config
        self.config = c
        self.x = np.concatenate([t_mm, np.zeros(3)])
        self.P_x = np.zeros((6, 6))
        self.P_x[:3, :3], self.P_x[3:, 3:] = cov_t, c.start_speed_mm_s**2 * I3
        self.R = np.array(R, dtype=np.float64)
        self.e = np.zeros(6)
        self.P_r = np.zeros((6, 6))
        self.P_r[:3, :3], self.P_r[3:, 3:] = cov_r, c.start_rate_rad_s**2 * I3

    def predict(self, dt: float) -> None:
        c = self.config
        F, Q = _cv(dt, c.accel_mm_s2**2)
        self.x, self.P_x = predict(self.x, self.P_x, F, Q)
        F, Q = _cv(dt, c.angular_accel_rad_s2**2)
        self.R = rotation_from_rodrigues(self.e[3:] * dt) @ self.R
        self.e, self.P_r = predict(np.concatenate([np.zeros(3), self.e[3:]]), self.P_r, F, Q)
        self.e[:3] = 0.0  # folded into R

    def update(self, t_mm: np.ndarray, R: np.ndarray, cov_t: np.ndarray,
               cov_r: np.ndarray) -> None:
        self.x, self.P_x = update(self.x, self.P_x, t_mm, cov_t, H)
        z = rodrigues_from_rotation(R @ self.R.T)
        self.e, self.P_r = update(self.e, self.P_r, z, cov_r, H)
        self.R = rotation_from_rodrigues(self.e[:3]) @ self.R
        self.e[:3] = 0.0

    @property
    def position_sd_mm(self) -> float:
        """RMS SD of the position over the three axes [mm]."""
        return float(np.sqrt(np.trace(self.P_x[:3, :3]) / 3))

    @property
    def rotation_sd_rad(self) -> float:
        return float(np.sqrt(np.trace(self.P_r[:3, :3]) / 3))
