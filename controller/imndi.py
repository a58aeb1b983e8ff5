"""IM-NDI: incremental-model-based nonlinear dynamic inversion (Sun et al. 2022, Section II).

Two controllers on the same online-identified extended incremental model (eq. 10, RLS eqs.
15-18, see controller.rls):

- ``ImndiController``: the literal one-step law, eq. (23), with Remarks 1-3 (exploration noise,
  sign-preserving lower bound on |G11|, saturation and rate limits). Defaults are the paper's.
  Options: the two readings of the derivative term (``kd_form``, see ``error_dynamics_roots``)
  and the paper's multi-rate arrangement (``host_rate_hz``: identifier and law at the host's
  rate on the samples held between 60 Hz link ticks, RLS on every host step or only on fresh
  samples; Sun et al. 2022, Section IV).
- ``OnlineModelController``: what both laws share (the model, its RLS, the limits); the
  project's recommended law on it, ``controller.horizon.HorizonImndiController``, lives in its
  own module.

Units: y in mm, u in deg, dt in s. Shapes: p outputs, m inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.base import Controller, InputLimits
from controller.errors import ControllerError
from controller.inversion import bound_effectiveness, bounded_inverse_2x2, safe_inverse_solve
from controller.rls import IncrementalModel

KD_FORMS = ("explicit", "implicit")
RLS_ON = ("every", "fresh")


def error_dynamics_roots(kp: float, kd: float, dt_s: float, kd_form: str = "explicit"
                         ) -> np.ndarray:
    """Roots of the error dynamics that eq. (23) imposes with an exact model (SPEC.md sec. 5).

    explicit, eq. (21) as printed: e[t+1] - e[t] = -kp dt e[t] - kd (e[t] - e[t-1]), i.e.
    z^2 - (1 - kp dt - kd) z - kd = 0; the product of the roots is -kd, so kd > 1 puts one
    outside the unit circle. implicit, (20) discretised at t+1: e[t+1] - e[t] = -kp dt e[t]
    - kd (e[t+1] - e[t]), i.e. z = 1 - kp dt / (1 + kd). Returns the roots (complex array).
    """
    if kd_form == "explicit":
        return np.roots([1.0, -(1.0 - kp * dt_s - kd), -kd]).astype(complex)
    if kd_form == "implicit":
        return np.array([1.0 - kp * dt_s / (1.0 + kd)], dtype=complex)
    raise ControllerError(f"kd_form must be one of {KD_FORMS}, found {kd_form!r}")


@dataclass(frozen=True)
class ImndiConfig:
    """Literal IM-NDI (eq. 23). Defaults: Sun et al. 2022 Section II settings.

    g11_min_mm_per_deg: lower bound on |diag(G11)| (Remark 2); the paper gives no value.
    exploration_std_deg: Gaussian exploration noise on du (Remark 1), per law step.
    identify_after_samples: RLS off for the first samples (the paper: on after 1.5 s).
    kd_form: "explicit" (eq. 21 as printed: -kp dt e - kd de) or "implicit" (de taken at t+1:
    -kp dt e / (1 + kd)); see error_dynamics_roots.
    host_rate_hz: 0 = the law runs once per sample (dt_s, the link period); > 0 = identifier
    and law run at this rate on the host (Sun et al. 2022: 500 Hz), with dt = 1 / host_rate_hz
    in kp dt and a window of N host steps: at each link sample the host runs the host steps
    until the next one (8 or 9 at 500 / 60 Hz), the first on the fresh sample, the others on
    the same held sample, the reference interpolated from the preview; the first step's
    command crosses the link now, the later ones reach the servos lumped at the next link
    sample (commands cross the link at 1 / dt_s).
    rls_on: with a host rate, RLS on "every" host step (held samples too) or on "fresh"
    samples only (the regressor still advances every host step).
    """

    window: int = 50
    forgetting: float = 0.99995
    cov0: float = 1e3
    kp: float = 22.5
    kd: float = 1.5
    dt_s: float = 1.0 / 60.0
    g11_min_mm_per_deg: float = 0.02
    exploration_std_deg: float = 0.05
    identify_after_samples: int = 0
    kd_form: str = "explicit"
    host_rate_hz: float = 0.0
    rls_on: str = "every"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.dt_s <= 0:
            raise ControllerError(f"dt_s must be > 0, found {self.dt_s}")
        if self.kd_form not in KD_FORMS:
            raise ControllerError(f"kd_form must be one of {KD_FORMS}, found {self.kd_form!r}")
        if self.rls_on not in RLS_ON:
            raise ControllerError(f"rls_on must be one of {RLS_ON}, found {self.rls_on!r}")
        if self.host_rate_hz and not (math.isfinite(self.host_rate_hz)
                                      and self.host_rate_hz * self.dt_s >= 1.0 - 1e-9):
            raise ControllerError(
                f"host_rate_hz must be 0 (the law at the sample rate) or >= the sample rate "
                f"{1.0 / self.dt_s:g} Hz, found {self.host_rate_hz}"
            )
        if self.g11_min_mm_per_deg <= 0:
            raise ControllerError(
                f"g11_min_mm_per_deg must be > 0 (Remark 2), found {self.g11_min_mm_per_deg}"
            )
        if self.exploration_std_deg < 0:
            raise ControllerError(
                f"exploration_std_deg must be >= 0, found {self.exploration_std_deg}"
            )


class OnlineModelController(Controller):
    """A controller on the online incremental model (``self.model``): every committed
    command enters the model's input history; a missing measurement enters as NaN
    (the model skips that update) and the command is held."""

    def _after_commit(self) -> None:
        self.model.commit_input(self.u)

    def _on_missing(self) -> None:
        self.model.observe(np.full(self.model.p, np.nan))
        self.model.commit_input(self.u)
        self.last_eps = np.full(self.model.p, np.nan)


class ImndiController(OnlineModelController):
    """Literal IM-NDI, eq. (23):

    u[t] = u[t-1] + G11^-1 (dy_ref[t] - F Ybar[t] - G12 Ubar'[t-1] - kp dt e[t] - kd de[t])

    e = y - y_ref; G11 = G[:, :m] (effect of du[t]); G12 = G[:, m:] (effect of du[t-1..t-N+1]).
    kd_form "implicit": the last two terms become -kp dt e[t] / (1 + kd). With host_rate_hz,
    t counts host steps (see ImndiConfig).
    """

    def __init__(
        self, p: int = 2, m: int = 2, config: ImndiConfig | None = None,
        limits: InputLimits | None = None,
    ) -> None:
        super().__init__(p, m, limits)
        self.config = cfg = config or ImndiConfig()
        self.model = IncrementalModel(p, m, cfg.window, cfg.forgetting, cfg.cov0)
        self.rng = np.random.default_rng(cfg.seed)
        g_min = np.zeros((p, m))
        k = min(p, m)
        g_min[np.arange(k), np.arange(k)] = cfg.g11_min_mm_per_deg
        self.g_min = g_min
        self.e_prev: np.ndarray | None = None  # general path; the 2x2 path keeps _prev_2x2
        self.y_ref_prev: np.ndarray | None = None
        self.n_samples = 0
        self.last_eps = np.full(p, np.nan)  # RLS a-priori prediction error, mm
        self.last_g11 = np.full((p, m), np.nan)  # identified G11 before the bound, mm/deg
        dt_law = 1.0 / cfg.host_rate_hz if cfg.host_rate_hz else cfg.dt_s
        if cfg.kd_form == "implicit":  # (1 + kd)(e[t+1] - e[t]) = -kp dt e[t]
            self._kp_dt, self._kd = cfg.kp * dt_law / (1.0 + cfg.kd), 0.0
        else:  # eq. (21) as printed
            self._kp_dt, self._kd = cfg.kp * dt_law, cfg.kd
        # multi-rate host: host steps per link sample, limits per host step, the host's command
        self._host_per_sample = cfg.host_rate_hz * cfg.dt_s if cfg.host_rate_hz else 0.0
        self._n_link = 0
        self._host_u = self.u.copy()
        self._host_refs: list[np.ndarray] = []
        self._y_held = np.zeros(p)
        self._host_limits = None
        if cfg.host_rate_hz:
            self.preview_steps = 1  # the reference's increment over the link period
            lim = self.limits
            self._host_limits = InputLimits(lim.u_min_deg, lim.u_max_deg,
                                            lim.du_max_deg / self._host_per_sample)
        self._n_y = n_y = self.model.n_y
        self._n_u_prev_end = n_y + (cfg.window - 1) * m
        self._bind_theta_views()
        self._fast_2x2 = p == m == 2
        self._prev_2x2: tuple | None = None  # (e0, e1, y_ref0, y_ref1) of the fast 2x2 law

    def _bind_theta_views(self) -> None:
        """Views of the model's Theta (RLS updates it in place): F, G11, G12 of eq. (23)."""
        n_y, m, theta = self._n_y, self.m, self.model.theta
        self._theta = theta
        self._f = theta[:n_y].T  # F (p, N p)
        self._g11 = theta[n_y : n_y + m].T  # G11 (p, m)
        self._g12 = theta[n_y + m :].T  # G12 (p, (N - 1) m)

    def _compute(self, y, y_ref, ref_preview):
        identify = self.n_samples >= self.config.identify_after_samples
        self.n_samples += 1
        if self._host_limits is None:
            return self._law(y, y_ref, self.u, identify)
        # multi-rate: the host steps until the next link sample; the first on the fresh y
        n = self._host_steps_now()
        ramp = (np.zeros(self.p) if ref_preview is None or ref_preview.shape[0] < 2
                else (ref_preview[1] - ref_preview[0]) / n)
        self._host_refs = [y_ref + j * ramp for j in range(n)]
        self._y_held = y
        return self._law(y, self._host_refs[0], self._host_u, identify)

    def _host_steps_now(self) -> int:
        """Host steps from this link sample to the next (8 or 9 at 500 Hz over 60 Hz)."""
        k, r = self._n_link, self._host_per_sample
        self._n_link += 1
        return max(1, math.floor((k + 1) * r + 1e-9) - math.floor(k * r + 1e-9))

    def _after_commit(self) -> None:
        self.model.commit_input(self.u)
        if self._host_limits is None:
            return
        # the later host steps of this link period, on the held sample; their commands reach
        # the servos at the next link sample
        cfg, eps, u = self.config, self.last_eps, self.u
        identify = cfg.rls_on == "every" and self.n_samples > cfg.identify_after_samples
        for y_ref in self._host_refs[1:]:
            u = self._host_limits.apply(u, self._law(self._y_held, y_ref, u, identify))
            self.model.commit_input(u)
        self._host_u = u
        self.last_eps = eps  # the RLS error of the fresh sample

    def _on_missing(self) -> None:
        if self._host_limits is None:
            return super()._on_missing()
        for _ in range(self._host_steps_now()):
            super()._on_missing()
        self._host_u = self.u.copy()

    def _law(self, y, y_ref, u_base, identify: bool) -> np.ndarray:
        """One step of eq. (23) from the command u_base (m,): observe y (RLS if identify), then
        u_base + du."""
        cfg, model = self.config, self.model
        if model.theta is not self._theta:  # model or Theta replaced from outside
            self._bind_theta_views()
        self.last_eps = model.observe_finite(y, identify=identify)  # step() checked y
        z, n_y = model.z, self._n_y
        # F Ybar[t] and G12 Ubar'[t-1] (Ubar' = du[t-1] .. du[t-N+1])
        f_ybar = self._f @ z[:n_y]
        g12_ubar = self._g12 @ z[n_y : self._n_u_prev_end]
        g11 = self._g11
        self.last_g11 = g11.copy()
        if self._fast_2x2:
            return self._law_2x2(y, y_ref, f_ybar, g12_ubar, g11, u_base)
        e = y - y_ref
        if self.e_prev is None:
            de = dy_ref = np.zeros(self.p)
        else:
            de = e - self.e_prev
            dy_ref = y_ref - self.y_ref_prev
        self.e_prev, self.y_ref_prev = e, y_ref.copy()
        v = dy_ref - f_ybar - g12_ubar - self._kp_dt * e - self._kd * de
        du = safe_inverse_solve(bound_effectiveness(g11, self.g_min), v, cfg.g11_min_mm_per_deg)
        if cfg.exploration_std_deg > 0:
            du = du + self.rng.normal(0.0, cfg.exploration_std_deg, self.m)
        return u_base + du

    def _law_2x2(self, y, y_ref, f_ybar, g12_ubar, g11, u_base) -> np.ndarray:
        """Eq. (23) for p = m = 2 on Python floats: the same IEEE operations in the same order
        as the array code (bit-identical commands), without the per-call overhead of numpy on
        2-vectors. Keeps (e, y_ref) of the previous sample in ``_prev_2x2``."""
        cfg = self.config
        y0, y1 = y.tolist()
        r0, r1 = y_ref.tolist()
        e0, e1 = y0 - r0, y1 - r1
        if self._prev_2x2 is None:
            de0 = de1 = dr0 = dr1 = 0.0
        else:
            pe0, pe1, pr0, pr1 = self._prev_2x2
            de0, de1, dr0, dr1 = e0 - pe0, e1 - pe1, r0 - pr0, r1 - pr1
        self._prev_2x2 = (e0, e1, r0, r1)
        f0, f1 = f_ybar.tolist()
        h0, h1 = g12_ubar.tolist()
        kp_dt, kd = self._kp_dt, self._kd
        v0 = dr0 - f0 - h0 - kp_dt * e0 - kd * de0
        v1 = dr1 - f1 - h1 - kp_dt * e1 - kd * de1
        du = bounded_inverse_2x2(g11.tolist(), v0, v1, cfg.g11_min_mm_per_deg)
        if du is None:
            du = safe_inverse_solve(
                bound_effectiveness(g11, self.g_min), np.array([v0, v1]), cfg.g11_min_mm_per_deg
            ).tolist()
        du0, du1 = du
        if cfg.exploration_std_deg > 0:
            n0, n1 = self.rng.normal(0.0, cfg.exploration_std_deg, 2).tolist()
            du0, du1 = du0 + n0, du1 + n1
        u0, u1 = u_base.tolist()
        return np.array([u0 + du0, u1 + du1])
