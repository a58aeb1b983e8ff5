"""Per-marker Kalman tracking (constant velocity, positions measured).

- `MarkerKalman`: constant-velocity Kalman filters, one per marker, batched over
  markers. The same equations as filterpy's `KalmanFilter` (the textbook names x,
  P, F, Q, H, R, K; Joseph-form covariance update); `FilterpyMarkers` holds one
  `filterpy.kalman.KalmanFilter` per marker and is the reference the tests
  compare against (agreement ~1e-12). The batched form exists because one filterpy
  object per marker costs a Python call per marker and step.

Missing positions are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from numba import njit

from irtrack.records.errors import ConfigError


def constant_velocity_model(dt_s: float, accel_std_mm_s2: float):
    """(F (6, 6), Q (6, 6)) of a 3-D constant-velocity model, state [p (mm), v (mm/s)].

    Q: discrete white-noise acceleration (filterpy's Q_discrete_white_noise, per axis).
    """
    F = np.eye(6)
    F[:3, 3:] = dt_s * np.eye(3)  # p' = p + v dt
    q = Q_discrete_white_noise(dim=2, dt=dt_s, var=accel_std_mm_s2**2)
    Q = np.zeros((6, 6))
    for a in range(3):
        Q[np.ix_([a, a + 3], [a, a + 3])] = q
    return F, Q


H_POSITION = np.hstack([np.eye(3), np.zeros((3, 3))])


@dataclass(frozen=True)
class KalmanConfig:
    """Noise model of the marker filters.

    Attributes:
        accel_std_mm_s2: white-noise acceleration [mm/s^2] (a 1 mm heave at 12 Hz
            peaks at 5.7e3 mm/s^2; a 4 mm, 6 rad/s morph at 1.4e2 mm/s^2).
        meas_std_mm: measurement noise of a triangulated marker [mm].
        init_vel_std_mm_s: initial velocity uncertainty [mm/s].
    """

    accel_std_mm_s2: float = 5.0e3
    meas_std_mm: float = 0.05
    init_vel_std_mm_s: float = 200.0

    def __post_init__(self):
        for name in ("accel_std_mm_s2", "meas_std_mm", "init_vel_std_mm_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"KalmanConfig.{name} must be > 0, found {v!r}")


@njit(cache=True)
def _predict(xs, P2, F, Q):
    """In place, per filter: x = F x (xs (n, 2, 3)); P = (F P) F^T + Q (P2 (n, 2, 2))."""
    for k in range(xs.shape[0]):
        for a in range(3):
            x0, x1 = xs[k, 0, a], xs[k, 1, a]
            xs[k, 0, a] = F[0, 0] * x0 + F[0, 1] * x1
            xs[k, 1, a] = F[1, 0] * x0 + F[1, 1] * x1
        p00, p01, p10, p11 = P2[k, 0, 0], P2[k, 0, 1], P2[k, 1, 0], P2[k, 1, 1]
        a00 = F[0, 0] * p00 + F[0, 1] * p10  # A = F P
        a01 = F[0, 0] * p01 + F[0, 1] * p11
        a10 = F[1, 0] * p00 + F[1, 1] * p10
        a11 = F[1, 0] * p01 + F[1, 1] * p11
        P2[k, 0, 0] = a00 * F[0, 0] + a01 * F[0, 1] + Q[0, 0]  # A F^T + Q
        P2[k, 0, 1] = a00 * F[1, 0] + a01 * F[1, 1] + Q[0, 1]
        P2[k, 1, 0] = a10 * F[0, 0] + a11 * F[0, 1] + Q[1, 0]
        P2[k, 1, 1] = a10 * F[1, 0] + a11 * F[1, 1] + Q[1, 1]


@njit(cache=True)
def _update(xs, P2, z_mm, mask, r):
    """In place, the filters where mask (n,): y = z - H x; S = P00 + r; K = P H^T / S;
    x = x + K y; P = (I - K H) P (I - K H)^T + K r K^T (Joseph form)."""
    for k in range(xs.shape[0]):
        if not mask[k]:
            continue
        p00, p01, p10, p11 = P2[k, 0, 0], P2[k, 0, 1], P2[k, 1, 0], P2[k, 1, 1]
        s = p00 + r
        k0, k1 = p00 / s, p10 / s
        for a in range(3):
            y = z_mm[k, a] - xs[k, 0, a]
            xs[k, 0, a] = xs[k, 0, a] + k0 * y
            xs[k, 1, a] = xs[k, 1, a] + k1 * y
        i00, i10 = 1.0 - k0, -k1  # I - K H = [[i00, 0], [i10, 1]]
        b00 = i00 * p00  # B = (I - K H) P
        b01 = i00 * p01
        b10 = i10 * p00 + p10
        b11 = i10 * p01 + p11
        P2[k, 0, 0] = b00 * i00 + r * k0 * k0  # B (I - K H)^T + r K K^T
        P2[k, 0, 1] = b00 * i10 + b01 + r * k0 * k1
        P2[k, 1, 0] = b10 * i00 + r * k1 * k0
        P2[k, 1, 1] = b10 * i10 + b11 + r * k1 * k1


class MarkerKalman:
    """n constant-velocity Kalman filters, batched (same maths as filterpy's).

    State [p (mm), v (mm/s)] per marker and axis. Because F, Q, R and the initial
    P are the same for the three axes and H observes positions only, the 6 x 6
    covariance of every marker stays kron(P2, I3) with a 2 x 2 (position,
    velocity) block P2: the filter is run on P2 (n, 2, 2) and x (n, 2, 3), which
    is exact (the test compares with filterpy's 6-state filters) and ~5x cheaper.

    Attributes (views of the full 6-state filter): `x` (n, 6), `P` (n, 6, 6).
    """

    def __init__(self, n: int, config: KalmanConfig | None = None):
        self.config = config or KalmanConfig()
        self.xs = np.full((n, 2, 3), np.nan)  # [position; velocity] x axes
        self.P2 = np.tile(np.eye(2), (n, 1, 1))
        self.active = np.zeros(n, bool)
        self.r = self.config.meas_std_mm**2  # R = r I3
        self._model_dt = None

    def _model(self, dt_s: float):
        """The per-axis (F2, Q2) (2, 2) of constant_velocity_model (filterpy's
        Q_discrete_white_noise, the same float operations) for dt_s [s]."""
        if self._model_dt != dt_s:
            dt = float(dt_s)
            var = self.config.accel_std_mm_s2**2
            self._F2 = np.array([[1.0, dt], [0.0, 1.0]])
            self._Q2 = np.array([[.25 * dt**4 * var, .5 * dt**3 * var],
                                 [.5 * dt**3 * var, dt**2 * var]])
            self._model_dt = dt_s
        return self._F2, self._Q2

    def start(self, index: np.ndarray, z_mm: np.ndarray) -> None:
        """Start filters `index` (k,) at positions z_mm (k, 3), velocity 0."""
        c = self.config
        self.xs[index, 0] = z_mm
        self.xs[index, 1] = 0.0
        self.P2[index] = np.diag([c.meas_std_mm**2, c.init_vel_std_mm_s**2])
        self.active[index] = True

    def stop(self, index: np.ndarray) -> None:
        self.active[index] = False
        self.xs[index] = np.nan

    def predict(self, dt_s: float) -> None:
        """x = F x; P = F P F^T + Q (all filters; inactive ones hold NaN), in place."""
        F, Q = self._model(dt_s)
        _predict(self.xs, self.P2, F, Q)

    def update(self, z_mm: np.ndarray, mask: np.ndarray) -> None:
        """Measurement update of the filters where `mask` (n,) with z_mm (n, 3).

        y = z - H x; S = H P H^T + R; K = P H^T S^-1; x = x + K y;
        P = (I - K H) P (I - K H)^T + K R K^T (Joseph form, as filterpy).
        With H = [1 0] per axis S is a scalar and K a 2-vector per marker.
        """
        _update(self.xs, self.P2, np.ascontiguousarray(z_mm, dtype=np.float64),
                np.ascontiguousarray(mask, dtype=np.bool_), float(self.r))

    @property
    def x(self) -> np.ndarray:
        """(n, 6) states [p, v]."""
        return self.xs.reshape(len(self.xs), 6)

    @property
    def P(self) -> np.ndarray:
        """(n, 6, 6) covariances kron(P2, I3)."""
        return np.kron(self.P2, np.eye(3))

    @property
    def position_mm(self) -> np.ndarray:
        """(n, 3) current state position [mm], NaN for inactive filters."""
        return np.where(self.active[:, None], self.xs[:, 0], np.nan)

    @property
    def position_std_mm(self) -> np.ndarray:
        """(n,) standard deviation of each position coordinate [mm]."""
        return np.sqrt(self.P2[:, 0, 0])


class FilterpyMarkers:
    """The reference form: one `filterpy.kalman.KalmanFilter` per marker, same model
    as `MarkerKalman` (slow; for tests and as the readable statement of the model)."""

    def __init__(self, n: int, config: KalmanConfig | None = None):
        self.config = config or KalmanConfig()
        self.filters = []
        for _ in range(n):
            kf = KalmanFilter(dim_x=6, dim_z=3)
            kf.H = H_POSITION.copy()
            kf.R = self.config.meas_std_mm**2 * np.eye(3)
            self.filters.append(kf)
        self.active = np.zeros(n, bool)

    def start(self, index, z_mm) -> None:
        c = self.config
        for i, z in zip(np.atleast_1d(index), np.atleast_2d(z_mm), strict=True):
            kf = self.filters[i]
            kf.x = np.concatenate([z, np.zeros(3)])[:, None]
            kf.P = np.diag([c.meas_std_mm**2] * 3 + [c.init_vel_std_mm_s**2] * 3)
            self.active[i] = True

    def predict(self, dt_s: float) -> None:
        F, Q = constant_velocity_model(dt_s, self.config.accel_std_mm_s2)
        for kf in self.filters:
            kf.predict(F=F, Q=Q)

    def update(self, z_mm, mask) -> None:
        for i in np.flatnonzero(mask):
            self.filters[i].update(z_mm[i][:, None])

    @property
    def x(self) -> np.ndarray:
        return np.stack([kf.x[:, 0] for kf in self.filters])

    @property
    def P(self) -> np.ndarray:
        return np.stack([kf.P for kf in self.filters])
