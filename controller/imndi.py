"""IM-NDI: incremental-model-based nonlinear dynamic inversion (Sun et al. 2022, Section II).

Two controllers on the same online-identified extended incremental model (eq. 10, RLS eqs.
15-18, see controller.rls):

- ``ImndiController``: the literal one-step law, eq. (23), with Remarks 1-3 (exploration noise,
  sign-preserving lower bound on |G11|, saturation and rate limits). Defaults are the paper's.
  Options: the two readings of the derivative term (``kd_form``, see ``error_dynamics_roots``)
  and the paper's multi-rate arrangement (``host_rate_hz``: identifier and law at the host's
  rate on the samples held between 60 Hz link ticks, RLS on every host step or only on fresh
  samples; Sun et al. 2022, Section IV).
- ``HorizonImndiController``: the law the project recommends. Same model, same inversion idea,
  but the model is rolled forward H samples and the increments are chosen so that the predicted
  outputs follow the (known, previewed) reference over the whole horizon, with a small increment
  penalty; the first increment is applied (receding horizon). With H = 1, no penalty and no
  preview it reduces to a one-step inversion like eq. (23). It warms the model up for a few
  seconds under a given policy (FF) plus exploration noise before closing the loop (the paper
  switches identification on after 1.5 s of open-loop excitation).

Units: y in mm, u in deg, dt in s. Shapes: p outputs, m inputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller.base import Controller, InputLimits
from controller.errors import ControllerError
from controller.inversion import _bounded_inverse_2x2, bound_effectiveness, safe_inverse_solve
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


class _OnlineModelController(Controller):
    """A controller on the online incremental model (``self.model``): every committed
    command enters the model's input history; a missing measurement enters as NaN
    (the model skips that update) and the command is held."""

    def _after_commit(self) -> None:
        self.model.commit_input(self.u)

    def _on_missing(self) -> None:
        self.model.observe(np.full(self.model.p, np.nan))
        self.model.commit_input(self.u)
        self.last_eps = np.full(self.model.p, np.nan)


class ImndiController(_OnlineModelController):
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
        du = _bounded_inverse_2x2(g11.tolist(), v0, v1, cfg.g11_min_mm_per_deg)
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


Policy = Callable[[np.ndarray, np.ndarray, "np.ndarray | None"], np.ndarray]


@dataclass(frozen=True)
class HorizonConfig:
    """Receding-horizon IM-NDI (the project's recommended law). Units: mm, deg, s.

    horizon: H predicted samples; du_penalty: weight on du^2 (mm^2/deg^2) against the tracking
    error; warmup_samples: samples under the warm-up policy with exploration before the law takes
    over; exploration_std_deg: standard deviation of the warm-up excitation, deg;
    exploration_bandwidth_hz: its band, a first-order low-pass of white noise (math.inf: white);
    exploration_rate_deg_s: the limit on its rate (math.inf: none); exploration_std_closed_deg:
    white noise on du after the warm-up. The excitation is band- and rate-limited so that the
    commands stay readable and kinder to a servo: white noise of 1 deg per sample, through a
    backlash inverse that switches on every reversal, makes them jump 10-15 deg per sample all
    through the warm-up (and the model it leaves chatters after it). The default band (8 Hz,
    1 deg per sample) keeps the high-frequency content the model needs at omega = 12 rad/s; a
    2 Hz band gives smoother commands still but a model that reaches less of the reference
    there (L_b about 0.1 mm lower).
    coast_samples: missing samples in a row (after the warm-up) on which the law runs on the
    model's own prediction of the outputs (nothing identified), before it holds.
    """

    window: int = 10
    forgetting: float = 0.9995
    cov0: float = 1e3
    horizon: int = 8
    du_penalty: float = 3e-3
    warmup_samples: int = 180
    exploration_std_deg: float = 1.0
    exploration_bandwidth_hz: float = 8.0
    exploration_rate_deg_s: float = 60.0
    exploration_std_closed_deg: float = 0.05
    dt_s: float = 1.0 / 60.0
    coast_samples: int = 30
    seed: int = 0

    def __post_init__(self) -> None:
        if self.coast_samples < 0:
            raise ControllerError(f"coast_samples must be >= 0, found {self.coast_samples}")
        if self.horizon < 1:
            raise ControllerError(f"horizon must be >= 1, found {self.horizon}")
        if self.du_penalty < 0:
            raise ControllerError(f"du_penalty must be >= 0, found {self.du_penalty}")
        if not (self.exploration_bandwidth_hz > 0 and self.exploration_rate_deg_s > 0):
            raise ControllerError(
                "exploration_bandwidth_hz and exploration_rate_deg_s must be > 0 (math.inf: no"
                f" limit), found {self.exploration_bandwidth_hz}, {self.exploration_rate_deg_s}"
            )


class HorizonImndiController(_OnlineModelController):
    """IM-NDI with an H-step prediction of the identified incremental model.

    At each fresh sample: roll eq. (10) forward H samples from the current regressor, once with
    zero future increments (free response) and once per unit increment (forced responses, the
    model is linear in du); choose du[t..t+H-1] minimising
    sum_k |y_hat[t+k] - r[t+k]|^2 + du_penalty sum_k |du[t+k]|^2; apply du[t].
    ``ref_preview`` (H+1, p) gives r[t..t+H]; without it the reference is held at y_ref.
    ``extra_outputs``: measured outputs beyond the p tracked ones (y has p + extra_outputs
    entries), identified and predicted with the same model (eq. 10 with p + extra outputs) but
    not in the cost: e.g. the neighbouring stations, whose motion reaches the tracked ones
    through the skin, so that the prediction carries the disturbance forward.
    """

    def __init__(
        self, p: int = 2, m: int = 2, config: HorizonConfig | None = None,
        limits: InputLimits | None = None, warmup_policy: Policy | None = None,
        extra_outputs: int = 0,
    ) -> None:
        super().__init__(p, m, limits)
        self.config = cfg = config or HorizonConfig()
        self.preview_steps = cfg.horizon
        self.n_extra = int(extra_outputs)
        self.coast_samples = cfg.coast_samples
        self.model = IncrementalModel(p + self.n_extra, m, cfg.window, cfg.forgetting, cfg.cov0)
        self.rng = np.random.default_rng(cfg.seed)
        self.warmup_policy = warmup_policy
        self.n_samples = 0
        self.last_eps = np.full(self.model.p, np.nan)
        self.planned_du = np.zeros((cfg.horizon, m))  # last plan of increments, deg
        self.excitation_deg = np.zeros(m)  # the warm-up excitation now, deg
        h = cfg.horizon
        # impulse scenarios: row 0 free response, row 1 + k*m + j: du[t+k]_j = 1; their
        # future increments sit in the rollout buffer once for all (see predict_responses)
        n_win, q = cfg.window, self.model.p + m
        self._rollout = np.zeros((1 + h * m, (h + n_win) * q))
        blocks = self._rollout.reshape(1 + h * m, h + n_win, q)
        for k in range(h):
            for j in range(m):
                blocks[1 + k * m + j, h - k, self.model.p + j] = 1.0
        self._acc = np.empty((1 + h * m, h + 1, self.model.p))
        # Theta row of each regressor entry in block order [dy[t-i]; du[t-i]], i = 0..N-1
        pm = self.model.p
        self._block_rows = np.concatenate([
            np.r_[i * pm : (i + 1) * pm, self.model.n_y + i * m : self.model.n_y + (i + 1) * m]
            for i in range(n_win)
        ])

    @property
    def closed(self) -> bool:
        """True once the warm-up is over and the horizon law drives the servos."""
        return self.n_samples > self.config.warmup_samples

    def predict_responses(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Free response y_free (H, p) and the forced-response matrix S (H p, H m) of the p
        tracked outputs, from y (p + n_extra,):

        y_hat[t+1..t+H] (flattened, H p) = y_free.ravel() + S @ du[t..t+H-1] (flattened, H m).
        """
        model, h, p, pt = self.model, self.config.horizon, self.model.p, self.p
        n_win, q = model.window, model.p + self.m
        # Regressors of all scenarios in one buffer of h + N time blocks [dy; du] (q,), newest
        # first: block b holds (dy[t+h-b], du[t+h-b]); the regressor of prediction step k
        # (dy_hat[t+k+1]) is blocks h-k .. h-k+N-1, i.e. a contiguous slice: no shifting.
        buf = self._rollout
        blocks = buf.reshape(buf.shape[0], h + n_win, q)
        blocks[:, h:, :p] = model.z[: model.n_y].reshape(n_win, p)  # dy[t] .. dy[t-N+1]
        blocks[:, h + 1 :, p:] = model.z[model.n_y : model.n - self.m].reshape(n_win - 1, self.m)
        theta_b = model.theta[self._block_rows]  # Theta rows in the block order
        n = model.n
        for k in range(h):
            lo = (h - k) * q
            buf[:, lo - q : lo - q + p] = buf[:, lo : lo + n] @ theta_b  # dy_hat[t+k+1]
        acc = self._acc  # y, then y_hat[t+1..t+H] by a running sum (same order as a loop)
        acc[:, 0] = y
        acc[:, 1:] = blocks[:, h - 1 :: -1, :p]  # dy_hat[t+1] .. dy_hat[t+H]
        np.cumsum(acc, axis=1, out=acc)
        ypred = acc[:, 1:, :pt]
        y_free = ypred[0].copy()
        s = (ypred[1:] - y_free).reshape(h * self.m, h * pt).T
        return y_free, s

    def _excite(self) -> np.ndarray:
        """The next sample of the warm-up excitation (m,), deg: white noise through a first-order
        low-pass of bandwidth f_c, e[t] = a e[t-1] + sqrt(1 - a^2) std n[t] with
        a = exp(-2 pi f_c dt) (stationary standard deviation std), its step clipped to
        rate dt. With an infinite band and rate it is white noise of that std."""
        cfg = self.config
        a = math.exp(-2.0 * math.pi * cfg.exploration_bandwidth_hz * cfg.dt_s)
        drawn = (a * self.excitation_deg
                 + math.sqrt(1.0 - a * a) * self.rng.normal(0.0, cfg.exploration_std_deg, self.m))
        if math.isfinite(cfg.exploration_rate_deg_s):
            step_max = cfg.exploration_rate_deg_s * cfg.dt_s
            drawn = self.excitation_deg + np.clip(drawn - self.excitation_deg, -step_max, step_max)
        self.excitation_deg = drawn
        return drawn

    def _compute(self, y, y_ref, ref_preview):
        self.last_eps = self.model.observe(y)
        self.n_samples += 1
        if not self.closed:
            base = self.u if self.warmup_policy is None else self.warmup_policy(
                y[: self.p], y_ref, ref_preview
            )
            return base + self._excite()
        return self._horizon_law(y, y_ref, ref_preview)

    def _coast(self, y, y_ref, ref_preview):
        """A sample with tracked outputs missing, after the warm-up: the model fills them with
        its prediction (all missing: no update now or on the next sample; some: the measured
        ones identified as usual) and the law runs on the model's outputs."""
        if not self.closed or self.model.y_last is None:
            return None
        self.model.observe(y)
        self.last_eps = np.full(self.model.p, np.nan)
        self.n_samples += 1
        return self._horizon_law(self.model.y_last.copy(), y_ref, ref_preview)

    def _horizon_law(self, y, y_ref, ref_preview):
        """The increments that make the predicted outputs follow the reference over the
        horizon (y (p + n_extra,) mm, the measured or predicted outputs); the first applied."""
        cfg = self.config
        h = cfg.horizon
        if ref_preview is None or ref_preview.shape[0] < h + 1:
            target = np.tile(y_ref, (h, 1))
        else:
            target = ref_preview[1 : h + 1]
        y_free, s = self.predict_responses(y)
        err = (target - y_free).ravel()
        a = s.T @ s + cfg.du_penalty * np.eye(h * self.m)
        rhs = s.T @ err
        try:
            if not (np.isfinite(a).all() and np.isfinite(rhs).all()):
                raise np.linalg.LinAlgError("non-finite normal equations")
            plan = np.linalg.solve(a, rhs)
        except np.linalg.LinAlgError:  # a model thrown off by garbage: the base holds
            return np.full(self.m, np.nan)
        self.planned_du = plan.reshape(h, self.m)  # du[t..t+H-1], deg
        du = plan[: self.m]
        if cfg.exploration_std_closed_deg > 0:
            du = du + self.rng.normal(0.0, cfg.exploration_std_closed_deg, self.m)
        return self.u + du

