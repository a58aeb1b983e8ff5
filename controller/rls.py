"""Extended incremental model and its recursive least-squares identifier.

Sun et al. 2022, eq. (10) (Theorem 1) and eqs. (14)-(18). With p outputs, m inputs and a
window of N samples:

    dy[t+1] ~= F_t Ybar[t] + G_t Ubar[t]
    Ybar[t] = [dy[t]; dy[t-1]; ...; dy[t-N+1]]            (N p,)
    Ubar[t] = [du[t]; du[t-1]; ...; du[t-N+1]]            (N m,)

with dy[t] = y[t] - y[t-1] (output increment, mm) and du[t] = u[t] - u[t-1] (input increment,
deg). The regressor is z_t = [Ybar[t]; Ubar[t]] (N(p+m),) and the parameter matrix
Theta = [F^T; G^T] (N(p+m), p), so that dy_hat[t+1]^T = z_t^T Theta.

Missing data: a NaN measurement is never fed to the identifier; the model fills the gap with its
own prediction and skips the update that would use it; a sample with some outputs missing
keeps the increments of the others and fills the missing ones with the prediction (their error
zero), so that a dead sensor channel does not stop the identification of the rest.

Outliers (opt-in, ``outlier_sigma``): a sample whose a-priori error exceeds outlier_sigma times the
running RMS of the accepted errors is rejected like a missing one (no update on it or on the next
sample, its increment replaced by the prediction), so that one corrupted measurement cannot throw
Theta off; after ``outlier_run`` rejections in a row the sample is taken (a real step in the
output is learnt, not locked out).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas as _blas

from controller.errors import ControllerError


def rls_update(
    theta: np.ndarray,
    cov: np.ndarray,
    regressor: np.ndarray,
    target: np.ndarray,
    forgetting: float,
    cov_trace_max: float = np.inf,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One RLS step with exponential forgetting (Sun et al. 2022, eqs. 15-18).

    theta (n, p), cov (n, n) symmetric positive definite, regressor z (n,), target dy[t+1] (p,).
    Forgetting (division by gamma) is skipped while trace(cov) >= cov_trace_max, which bounds
    the covariance when excitation vanishes (windup). Returns (theta_new, cov_new, eps) where
    eps (p,) is the a-priori prediction error dy[t+1] - z^T theta (eq. 16). Pure: inputs are not
    modified.
    """
    z = regressor
    cov_z = cov @ z
    denom = forgetting + z @ cov_z  # gamma + z^T Cov z
    eps = target - z @ theta  # eq. (16)
    theta_new = theta + np.outer(cov_z, eps) / denom  # eq. (17)
    cov_new = cov - np.outer(cov_z, cov_z) / denom  # eq. (18), numerator
    if np.trace(cov_new) < cov_trace_max:
        cov_new = cov_new / forgetting  # eq. (18), forgetting
    cov_new = 0.5 * (cov_new + cov_new.T)  # symmetrise against round-off
    return theta_new, cov_new, eps


class IncrementalModel:
    """Online extended incremental model (eq. 10) identified by RLS (eqs. 15-18).

    Usage per sample t: ``observe(y[t])`` (updates Theta with the target dy[t] when the previous
    regressor is complete), then the controller decides u[t] and calls ``commit_input(u[t])``.
    After that, ``predict()`` gives dy_hat[t+1] (p,).

    p: outputs (mm), m: inputs (deg), window: N, forgetting: gamma in (0, 1], cov0: initial
    covariance scale (Cov0 = cov0 I), theta0: (N(p+m), p) initial Theta; default F0 = G0 = [I, 0]
    (the paper's). The covariance trace is capped at ``cov_trace_cap`` x trace(Cov0).
    outlier_sigma: the a-priori error gate in running RMS units (math.inf: off), active after
    outlier_warmup updates; the running mean square of the accepted errors forgets with
    outlier_memory samples.
    """

    def __init__(
        self,
        p: int,
        m: int,
        window: int,
        forgetting: float,
        cov0: float,
        theta0: np.ndarray | None = None,
        cov_trace_cap: float = 1.0,
        outlier_sigma: float = np.inf,
        outlier_warmup: int = 60,
        outlier_memory: int = 120,
        outlier_run: int = 2,
    ) -> None:
        if p < 1 or m < 1:
            raise ControllerError(f"p and m must be >= 1, found p={p}, m={m}")
        if window < 1:
            raise ControllerError(f"window N must be >= 1, found {window}")
        if not 0.0 < forgetting <= 1.0:
            raise ControllerError(f"forgetting gamma must be in (0, 1], found {forgetting}")
        if not cov0 > 0.0:
            raise ControllerError(f"cov0 must be > 0, found {cov0}")
        if not (outlier_sigma > 0 and outlier_warmup >= 0 and outlier_memory >= 1
                and outlier_run >= 0):
            raise ControllerError(
                "need outlier_sigma > 0 (inf: off), outlier_warmup >= 0, outlier_memory >= 1 and"
                f" outlier_run >= 0, found {outlier_sigma}, {outlier_warmup}, {outlier_memory},"
                f" {outlier_run}"
            )
        self.p, self.m, self.window = p, m, window
        self.forgetting = float(forgetting)
        self.n_y = window * p
        self.n = window * (p + m)
        if theta0 is None:
            theta0 = np.zeros((self.n, p))
            # F0 = [I, 0]: dy[t+1] depends on dy[t]; G0 = [I, 0]: and on du[t] (paper's choice).
            k = min(p, m)
            theta0[np.arange(p), np.arange(p)] = 1.0
            theta0[self.n_y + np.arange(k), np.arange(k)] = 1.0
        theta0 = np.asarray(theta0, dtype=float)
        if theta0.shape != (self.n, p):
            raise ControllerError(
                f"theta0 must have shape ({self.n}, {p}) = (N(p+m), p), found {theta0.shape}"
            )
        self.theta = theta0.copy()
        # Cov = scale * Q with Q symmetric, stored in its upper triangle (Fortran order for the
        # BLAS symmetric kernels): the rank-1 update touches one triangle, the forgetting
        # division is a scalar, and symmetry holds by construction.
        self._q = np.asfortranarray(np.eye(self.n))
        self._q_diag = self._q.reshape(-1, order="F")[:: self.n + 1]  # view of diag(Q)
        self._scale = float(cov0)
        self._dtheta_t = np.empty((p, self.n))  # work array of the Theta update
        self.cov_trace_max = float(cov_trace_cap) * self.n * float(cov0)
        self.z = np.zeros(self.n)  # [Ybar; Ubar] after the latest commit_input
        self.y_last: np.ndarray | None = None  # last y (measured or model-filled), mm
        self.u_last: np.ndarray | None = None  # last committed u, deg
        self._z_ready = False  # regressor z_{t-1} complete (has a committed du)
        self._skip_next_update = False
        self.n_updates = 0
        self.last_eps = np.full(p, np.nan)  # a-priori prediction error of the last update, mm
        self.outlier_sigma = float(outlier_sigma)
        self.outlier_warmup, self.outlier_run = int(outlier_warmup), int(outlier_run)
        self._eps_weight = 1.0 / float(outlier_memory)
        self._eps_ms = np.zeros(p)  # running mean square of the accepted a-priori errors
        self._rejected_run = 0
        self.n_outliers = 0  # samples rejected by the outlier gate
        self.n_non_finite = 0  # samples whose update would have made Theta non-finite

    @property
    def cov(self) -> np.ndarray:
        """Covariance Cov (n, n), symmetric (a copy)."""
        q = np.triu(self._q)
        return self._scale * (q + np.triu(q, 1).T)

    # -- blocks of Theta -------------------------------------------------------------------
    @property
    def F(self) -> np.ndarray:
        """(p, N p) effect of Ybar[t] on dy[t+1]."""
        return self.theta[: self.n_y].T

    @property
    def G(self) -> np.ndarray:
        """(p, N m) effect of Ubar[t] on dy[t+1]; G[:, :m] is G11 (effect of du[t])."""
        return self.theta[self.n_y :].T

    @property
    def Ybar(self) -> np.ndarray:
        return self.z[: self.n_y]

    @property
    def Ubar(self) -> np.ndarray:
        return self.z[self.n_y :]

    # -- data flow --------------------------------------------------------------------------
    def observe(self, y: np.ndarray, identify: bool = True) -> np.ndarray:
        """Take y[t] (p,), mm; update Theta on the target dy[t] if ``identify``.

        Returns eps (p,): the a-priori prediction error (NaN when no update was made). A NaN in
        y is a missing sample: the increment is filled with the model's prediction, no update is
        made now or at the next valid sample (whose increment spans the gap).
        """
        y = np.asarray(y, dtype=float)
        if np.isfinite(y).all():
            return self.observe_finite(y, identify)
        seen = np.isfinite(y)
        if self.y_last is not None and seen.any() and self._z_ready:
            # some outputs measured: the others take the model's prediction (zero error), so
            # that the identifier keeps learning from the measured ones
            return self.observe_finite(np.where(seen, y, self.y_last + self.z @ self.theta),
                                       identify)
        if self.y_last is not None:
            dy = self.z @ self.theta if self._z_ready else np.zeros(self.p)
            self._skip_next_update = True
            self._shift_in_dy(dy)
        return np.full(self.p, np.nan)

    def observe_forecast(self, y: np.ndarray) -> None:
        """Take y[t] (p,), mm, whose finite entries are forecast, not measured, and whose NaN
        ones are missing (they take the model's prediction): shifted in like a measurement,
        nothing identified on it or on the next sample (whose increment spans the gap)."""
        if self.y_last is None or not self._z_ready:
            self.observe(np.full(self.p, np.nan))
            return
        y = np.asarray(y, dtype=float)
        self.observe_finite(np.where(np.isfinite(y), y, self.y_last + self.z @ self.theta),
                            identify=False)
        self._skip_next_update = True

    def observe_finite(self, y: np.ndarray, identify: bool = True) -> np.ndarray:
        """``observe`` for a y (p,) float array already known finite (no conversion, no check)."""
        if self.y_last is None:
            self.y_last = y.copy()
            return np.full(self.p, np.nan)
        dy = y - self.y_last
        if identify and self._z_ready and not self._skip_next_update:
            if self.outlier_sigma < np.inf and self._is_outlier(dy):
                self.n_outliers += 1
                self._skip_next_update = True
                self._shift_in_dy(self.z @ self.theta)  # the sample taken as missing
                return np.full(self.p, np.nan)
            eps = self._update(dy)
            if self.outlier_sigma < np.inf:
                w = self._eps_weight if self.n_updates > 1 else 1.0
                self._eps_ms += w * (eps * eps - self._eps_ms)
        else:
            eps = np.full(self.p, np.nan)
        self._skip_next_update = False
        self._shift_in_dy(dy)
        return eps

    def _is_outlier(self, dy: np.ndarray) -> bool:
        """The a-priori error of dy (p,) beyond the gate (after the warm-up; never more than
        outlier_run samples in a row)."""
        if self.n_updates < self.outlier_warmup or self._rejected_run >= self.outlier_run:
            self._rejected_run = 0
            return False
        eps = dy - self.z @ self.theta
        if not np.isfinite(eps).all() or np.any(eps * eps > self.outlier_sigma**2 * self._eps_ms):
            self._rejected_run += 1
            return True
        self._rejected_run = 0
        return False

    def _shift_in_dy(self, dy: np.ndarray) -> None:
        """Advance y_last by dy (p,) and shift it into Ybar, newest first."""
        self.y_last = self.y_last + dy
        z = self.z
        z[self.p : self.n_y] = z[: self.n_y - self.p]
        z[: self.p] = dy

    def commit_input(self, u: np.ndarray) -> None:
        """Record the input u[t] (m,), deg, decided after observe(y[t]); shifts Ubar."""
        u = np.asarray(u, dtype=float)
        du = np.zeros(self.m) if self.u_last is None else u - self.u_last
        self.u_last = u.copy()
        z = self.z
        z[self.n_y + self.m :] = z[self.n_y : self.n - self.m]
        z[self.n_y : self.n_y + self.m] = du
        self._z_ready = self.y_last is not None

    def revise_input(self, u: np.ndarray) -> None:
        """Replace the input committed last, u[t], by u (m,), deg: its increment in Ubar and
        the last input move with it (e.g. a servo command held by a backlash inverse)."""
        if self.u_last is None:
            return
        u = np.asarray(u, dtype=float)
        self.z[self.n_y : self.n_y + self.m] += u - self.u_last
        self.u_last = u.copy()

    def predict(self) -> np.ndarray:
        """dy_hat[t+1] (p,), mm, from the current regressor (eq. 15)."""
        return self.z @ self.theta

    def _update(self, target: np.ndarray) -> np.ndarray:
        """In-place form of rls_update (same algebra, eqs. 15-18) on Cov = scale * Q."""
        eps, self._scale = rls_update_inplace(
            self.theta, self._q, self._q_diag, self._scale, self.z, target, self.forgetting,
            self.cov_trace_max, self._dtheta_t)
        if eps is None:  # an overflowing sample: no update on it
            self.n_non_finite += 1
            return np.full(self.p, np.nan)
        self.n_updates += 1
        self.last_eps = eps
        return eps


def rls_update_inplace(
    theta: np.ndarray, q: np.ndarray, q_diag: np.ndarray, scale: float, z: np.ndarray,
    target: np.ndarray, forgetting: float, cov_trace_max: float, dtheta_t: np.ndarray,
) -> tuple[np.ndarray | None, float]:
    """rls_update in place on Cov = scale * Q (eqs. 15-18): theta (n, p) and Q (n, n, Fortran
    order, upper triangle used) updated, q_diag a view of diag(Q), dtheta_t (p, n) work array.
    Returns (eps (p,), the new scale), or (None, scale) with nothing changed when the update
    would make Theta non-finite."""
    c = scale
    q_z = _blas.dsymv(1.0, q, z)  # Q z (upper triangle)
    cov_z = c * q_z  # Cov z
    denom = forgetting + float(z @ cov_z)  # gamma + z^T Cov z
    eps = target - z @ theta  # eq. (16)
    # eq. (17), in place: Theta^T += (eps / denom) (Cov z)^T
    # (on Theta^T, rows of length n; the same products and sums as np.outer, bit for bit)
    np.multiply((eps / denom)[:, None], cov_z, out=dtheta_t)
    if not np.isfinite(dtheta_t).all():
        return None, scale
    theta_t = theta.T
    np.add(theta_t, dtheta_t, out=theta_t)
    # eq. (18): Cov - Cov z z^T Cov / denom = scale (Q - (scale / denom) Qz (Qz)^T)
    _blas.dsyr(-c / denom, q_z, a=q, overwrite_a=1)
    if c * float(q_diag.sum()) < cov_trace_max:  # trace(Cov)
        c /= forgetting  # eq. (18), forgetting; skipped at the cap (anti-windup)
    if not 1e-8 < c < 1e8:  # keep Q well scaled
        q *= c
        c = 1.0
    return eps, c
