"""Receding-horizon IM-NDI: the law the project recommends (on Sun et al. 2022's model).

``HorizonImndiController``: the same online-identified extended incremental model as the
literal law (controller.imndi, eq. 10, RLS eqs. 15-18), the same inversion idea, but the model
is rolled forward H samples and the increments are chosen so that the predicted outputs follow
the (known, previewed) reference over the whole horizon, with a small increment penalty; the
first increment is applied (receding horizon). With H = 1, no penalty and no preview it
reduces to a one-step inversion like eq. (23). It warms the model up for a few seconds under a
given policy (FF) plus exploration noise before closing the loop (the paper switches
identification on after 1.5 s of open-loop excitation).

Units: y in mm, u in deg, dt in s. Shapes: p outputs, m inputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller.base import InputLimits
from controller.coast_predictor import ArForecast
from controller.errors import ControllerError
from controller.horizon_kernel import load_rollout, moving_penalty, responses
from controller.imndi import OnlineModelController
from controller.rls import IncrementalModel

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
    du_penalty_moving: the penalty on the increments of servo j while the previewed reference
    of station j moves by moving_mm or more over the horizon (None: du_penalty everywhere;
    needs one tracked output per servo, p = m): a law that tracks moving shapes more gently
    than it holds still ones and rejects a disturbance on them.
    coast_samples: missing samples in a row (after the warm-up) on which the law runs on the
    model's own prediction of the outputs (nothing identified), before it holds.
    coast_forecast_order, coast_forecast_window: while coasting, the extra outputs missing are
    forecast by an AR model of this order fitted on their last window samples when the gap
    starts (controller.coast_predictor.ArForecast; order 0: the model rolls them forward too).
    """

    window: int = 10
    forgetting: float = 0.9995
    cov0: float = 1e3
    horizon: int = 8
    du_penalty: float = 3e-3
    du_penalty_moving: float | None = None
    moving_mm: float = 0.05
    warmup_samples: int = 180
    exploration_std_deg: float = 1.0
    exploration_bandwidth_hz: float = 8.0
    exploration_rate_deg_s: float = 60.0
    exploration_std_closed_deg: float = 0.05
    dt_s: float = 1.0 / 60.0
    coast_samples: int = 30
    coast_forecast_order: int = 12
    coast_forecast_window: int = 240
    seed: int = 0

    def __post_init__(self) -> None:
        if self.coast_samples < 0:
            raise ControllerError(f"coast_samples must be >= 0, found {self.coast_samples}")
        if self.horizon < 1:
            raise ControllerError(f"horizon must be >= 1, found {self.horizon}")
        if self.du_penalty < 0:
            raise ControllerError(f"du_penalty must be >= 0, found {self.du_penalty}")
        if self.du_penalty_moving is not None and not (self.du_penalty_moving >= 0
                                                       and self.moving_mm > 0):
            raise ControllerError(f"du_penalty_moving must be >= 0 and moving_mm > 0, found"
                                  f" {self.du_penalty_moving}, {self.moving_mm}")
        if not (self.exploration_bandwidth_hz > 0 and self.exploration_rate_deg_s > 0):
            raise ControllerError(
                "exploration_bandwidth_hz and exploration_rate_deg_s must be > 0 (math.inf: no"
                f" limit), found {self.exploration_bandwidth_hz}, {self.exploration_rate_deg_s}"
            )


class HorizonImndiController(OnlineModelController):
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
    ``model``: a ready incremental model of p + extra_outputs outputs, m inputs and the
    config's window (default: controller.rls.IncrementalModel with the config's RLS settings;
    e.g. controller.banded_rls.BandedIncrementalModel for a structured one).
    """

    # the rollout's impulse scenarios: du[t+k]_j = 1 for every k < H (False: k = 0 only, the
    # others are its shifts; see _forced_matrix)
    impulses_at_every_step = True

    def __init__(
        self, p: int = 2, m: int = 2, config: HorizonConfig | None = None,
        limits: InputLimits | None = None, warmup_policy: Policy | None = None,
        extra_outputs: int = 0, model: IncrementalModel | None = None,
    ) -> None:
        super().__init__(p, m, limits)
        self.config = cfg = config or HorizonConfig()
        self.preview_steps = cfg.horizon
        self.n_extra = int(extra_outputs)
        self.coast_samples = cfg.coast_samples
        self.model = model or IncrementalModel(p + self.n_extra, m, cfg.window, cfg.forgetting,
                                               cfg.cov0)
        if (self.model.p, self.model.m, self.model.window) != (p + self.n_extra, m, cfg.window):
            raise ControllerError(
                f"model must have {p + self.n_extra} outputs, {m} inputs and window"
                f" {cfg.window}, found {self.model.p}, {self.model.m}, {self.model.window}")
        self.forecast = (ArForecast(self.n_extra, cfg.coast_forecast_order,
                                    cfg.coast_forecast_window)
                         if self.n_extra and cfg.coast_forecast_order else None)
        if cfg.du_penalty_moving is not None and p != m:
            raise ControllerError(f"du_penalty_moving needs one tracked output per servo, found"
                                  f" p = {p}, m = {m}")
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
        h_imp = h if self.impulses_at_every_step else 1
        self._rollout = np.zeros((1 + h_imp * m, (h + n_win) * q))
        self._blocks = blocks = self._rollout.reshape(1 + h_imp * m, h + n_win, q)
        for k in range(h_imp):
            for j in range(m):
                blocks[1 + k * m + j, h - k, self.model.p + j] = 1.0
        # Theta row of each regressor entry in block order [dy[t-i]; du[t-i]], i = 0..N-1
        pm = self.model.p
        self._block_rows = np.concatenate([
            np.r_[i * pm : (i + 1) * pm, self.model.n_y + i * m : self.model.n_y + (i + 1) * m]
            for i in range(n_win)
        ])
        self._theta_b = np.empty((self.model.n, pm))  # Theta's rows in the block order
        self._load_kernels()

    def _load_kernels(self) -> None:
        """Run the law's planning once on the zero state, its outputs dropped: numba loads the
        compiled kernels on their first call (tens of ms), which belongs here rather than on
        the first closed-loop sample. Nothing it writes is read before being rewritten."""
        h = self.config.horizon
        y_free, s = self.predict_responses(np.zeros(self.model.p))
        target = np.zeros((h, self.p))
        self._plan(s, (target - y_free).ravel(), self._penalty(target, np.zeros(self.p)))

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
        q = model.p + self.m
        # Regressors of all scenarios in one buffer of h + N time blocks [dy; du] (q,), newest
        # first: block b holds (dy[t+h-b], du[t+h-b]); the regressor of prediction step k
        # (dy_hat[t+k+1]) is blocks h-k .. h-k+N-1, i.e. a contiguous slice: no shifting.
        buf, theta_b = self._rollout, self._theta_b
        load_rollout(self._blocks, theta_b, model.z, model.theta, self._block_rows, h, p,
                     self.m)
        n = model.n
        for k in range(h):
            lo = (h - k) * q
            buf[:, lo - q : lo - q + p] = buf[:, lo : lo + n] @ theta_b  # dy_hat[t+k+1]
        y_free = np.empty((h, pt))
        forced = np.empty((buf.shape[0] - 1, h, pt))
        responses(self._blocks, y, h, pt, y_free, forced)
        return y_free, self._forced_matrix(forced)

    def _forced_matrix(self, forced: np.ndarray) -> np.ndarray:
        """S (H p, H m) from the forced responses (n_impulses, H, p) of the rollout: here one
        per (k, j), in the order of the impulse rows."""
        h, pt = self.config.horizon, self.p
        return forced.reshape(h * self.m, h * pt).T

    def revise_command(self, u: np.ndarray) -> None:
        """Replace the command of the last step by u (m,), deg (a wrapper that held the servo
        tells the law where it stands): the next increment starts from it and the model's
        input history records it."""
        self.u = np.asarray(u, dtype=float).copy()
        self.model.revise_input(self.u)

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
        self._record_extra()
        self.n_samples += 1
        if not self.closed:
            base = self.u if self.warmup_policy is None else self.warmup_policy(
                y[: self.p], y_ref, ref_preview
            )
            return base + self._excite()
        return self._horizon_law(y, y_ref, ref_preview)

    def _record_extra(self) -> None:
        if self.forecast is not None and self.model.y_last is not None:
            self.forecast.record(self.model.y_last[self.p :])

    def _coast(self, y, y_ref, ref_preview):
        """A sample with tracked outputs missing, after the warm-up: the model fills them with
        its prediction (all missing: no update now or on the next sample; some: the measured
        ones identified as usual) and the law runs on the model's outputs. Extra outputs
        missing too take the AR forecast (``forecast``, fitted when the gap starts; nothing
        identified now or on the next sample)."""
        if not self.closed or self.model.y_last is None:
            return None
        missing_extra = ~np.isfinite(y[self.p :])
        if self.forecast is not None and self._missing_run == 1:
            self.forecast.start_gap()
        ahead = self.forecast.forecast() if self.forecast is not None else None
        if ahead is not None and missing_extra.any():
            self.model.observe_forecast(np.r_[y[: self.p],
                                              np.where(missing_extra, ahead, y[self.p :])])
        else:
            self.model.observe(y)
        self._record_extra()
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
        plan = self._plan(s, (target - y_free).ravel(), self._penalty(target, y_ref))
        if plan is None:  # a model thrown off by garbage: the base holds
            return np.full(self.m, np.nan)
        self.planned_du = plan.reshape(h, self.m)  # du[t..t+H-1], deg
        du = plan[: self.m]
        if cfg.exploration_std_closed_deg > 0:
            du = du + self.rng.normal(0.0, cfg.exploration_std_closed_deg, self.m)
        return self.u + du

    def _penalty(self, target: np.ndarray, y_ref: np.ndarray):
        """The penalty on the plan's increments: du_penalty (a scalar), or with
        du_penalty_moving set an (H m,) vector in the plan's order, du_penalty_moving on the
        servos whose station's reference moves by moving_mm or more over [y_ref; target]
        (target (H, p) the previewed reference)."""
        cfg = self.config
        if cfg.du_penalty_moving is None:
            return cfg.du_penalty
        out = np.empty(target.size)
        moving_penalty(target, np.asarray(y_ref, dtype=float)[: self.p], cfg.moving_mm,
                       cfg.du_penalty_moving, cfg.du_penalty, out)
        return out

    def _plan(self, s: np.ndarray, err: np.ndarray, penalty) -> np.ndarray | None:
        """du[t..t+H-1] (H m,) minimising |S du - err|^2 + sum_i penalty_i du_i^2 (S (H p, H m),
        err (H p,) mm; penalty a scalar or one per increment, from _penalty), or None when the
        normal equations are not finite or singular."""
        a = s.T @ s + penalty * np.eye(s.shape[1])
        rhs = s.T @ err
        try:
            if not (np.isfinite(a).all() and np.isfinite(rhs).all()):
                raise np.linalg.LinAlgError("non-finite normal equations")
            return np.linalg.solve(a, rhs)
        except np.linalg.LinAlgError:
            return None
