"""Baselines with the IM-NDI interface ``step(y, y_ref, ref_preview=None) -> u``.

- ``FeedForward``: static 2x2 map from displacement to servo angle, identified by least squares
  from a static sweep (Sun et al. 2022, baseline FF; off-diagonal terms from unequal commands).
- ``IndiController``: single-step incremental law with a fixed effectiveness estimate B.
- ``PidController``: PID on e = y_ref - y through a static decoupler, with anti-windup.
Units: y in mm, u in deg.
"""

from __future__ import annotations

import numpy as np

from controller.base import Controller, InputLimits
from controller.errors import ControllerError
from controller.inversion import safe_inverse_solve


def fit_static_map(u_deg: np.ndarray, y_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares static map y = K u + c from a sweep.

    u_deg (n, m) steady servo commands, y_mm (n, p) steady displacements -> K (p, m) mm/deg,
    c (p,) mm. Needs n >= m + 1 points spanning all m inputs.
    """
    u_deg = np.asarray(u_deg, dtype=float)
    y_mm = np.asarray(y_mm, dtype=float)
    if u_deg.ndim != 2 or y_mm.ndim != 2 or u_deg.shape[0] != y_mm.shape[0]:
        raise ControllerError(
            f"expected u_deg (n, m) and y_mm (n, p) with the same n, found {u_deg.shape}, "
            f"{y_mm.shape}"
        )
    ok = np.all(np.isfinite(u_deg), axis=1) & np.all(np.isfinite(y_mm), axis=1)
    a = np.column_stack([u_deg[ok], np.ones(ok.sum())])
    if ok.sum() < a.shape[1] or np.linalg.matrix_rank(a) < a.shape[1]:
        raise ControllerError(
            f"static sweep has {ok.sum()} finite points not spanning the {u_deg.shape[1]} inputs;"
            " sweep each servo over several angles, including unequal commands"
        )
    coef, *_ = np.linalg.lstsq(a, y_mm[ok], rcond=None)
    return coef[:-1].T.copy(), coef[-1].copy()


class FeedForward(Controller):
    """u = K^+ (y_ref - c): inverse of the static map (K (p, m) mm/deg, c (p,) mm)."""

    def __init__(
        self, gain_mm_per_deg: np.ndarray, offset_mm: np.ndarray | None = None,
        limits: InputLimits | None = None,
    ) -> None:
        k = np.asarray(gain_mm_per_deg, dtype=float)
        if k.ndim != 2:
            raise ControllerError(f"gain_mm_per_deg must be (p, m), found shape {k.shape}")
        p, m = k.shape
        super().__init__(p, m, limits or InputLimits(du_max_deg=1e9))
        self.gain_mm_per_deg = k
        self.offset_mm = np.zeros(p) if offset_mm is None else np.asarray(offset_mm, float)
        self.inverse = np.linalg.pinv(k)  # (m, p) deg/mm

    def command(self, y_ref: np.ndarray) -> np.ndarray:
        """Static map alone: y_ref (p,) mm -> u (m,) deg, no limits."""
        return self.inverse @ (np.asarray(y_ref, float) - self.offset_mm)

    def _compute(self, y, y_ref, ref_preview):
        return self.command(y_ref)


class IndiController(Controller):
    """Single-step INDI: du = B^-1 (dy_ref - dy[t] - kp dt e - kd de), e = y - y_ref.

    B (p, m) mm/deg: fixed effectiveness estimate (e.g. the static map times a factor);
    the one-step model is dy[t+1] = dy[t] + B du[t].
    """

    def __init__(
        self, effectiveness_mm_per_deg: np.ndarray, kp: float = 22.5, kd: float = 1.5,
        dt_s: float = 1.0 / 60.0, limits: InputLimits | None = None,
    ) -> None:
        b = np.asarray(effectiveness_mm_per_deg, dtype=float)
        if b.ndim != 2:
            raise ControllerError(f"effectiveness must be (p, m), found shape {b.shape}")
        super().__init__(b.shape[0], b.shape[1], limits)
        self.b = b
        self.sigma_min = 1e-3 * max(np.linalg.norm(b, 2), 1e-12)
        self.kp, self.kd, self.dt_s = float(kp), float(kd), float(dt_s)
        self.y_prev: np.ndarray | None = None
        self.e_prev: np.ndarray | None = None
        self.ref_prev: np.ndarray | None = None

    def _compute(self, y, y_ref, ref_preview):
        e = y - y_ref
        dy = np.zeros(self.p) if self.y_prev is None else y - self.y_prev
        de = np.zeros(self.p) if self.e_prev is None else e - self.e_prev
        dref = np.zeros(self.p) if self.ref_prev is None else y_ref - self.ref_prev
        self.y_prev, self.e_prev, self.ref_prev = y.copy(), e, y_ref.copy()
        v = dref - dy - self.kp * self.dt_s * e - self.kd * de
        return self.u + safe_inverse_solve(self.b, v, self.sigma_min)

    def _on_missing(self) -> None:
        self.y_prev = None  # the next increment would span the gap
        self.e_prev = None


class PidController(Controller):
    """u = D (kp e + ki int(e) dt + kd de/dt), e = y_ref - y, D (m, p) deg/mm a static decoupler.

    Anti-windup by conditional integration: the integrator does not grow in a direction in which
    the command is saturated. Gains in 1, 1/s, s (on mm, through D).
    """

    def __init__(
        self, decoupler_deg_per_mm: np.ndarray, kp: float = 1.0, ki: float = 10.0,
        kd: float = 0.0, dt_s: float = 1.0 / 60.0, limits: InputLimits | None = None,
    ) -> None:
        d = np.asarray(decoupler_deg_per_mm, dtype=float)
        if d.ndim != 2:
            raise ControllerError(f"decoupler must be (m, p), found shape {d.shape}")
        super().__init__(d.shape[1], d.shape[0], limits)
        self.d = d
        self.kp, self.ki, self.kd, self.dt_s = float(kp), float(ki), float(kd), float(dt_s)
        self.integral = np.zeros(self.p)  # mm s
        self.e_prev: np.ndarray | None = None

    def _compute(self, y, y_ref, ref_preview):
        e = y_ref - y
        de_dt = np.zeros(self.p) if self.e_prev is None else (e - self.e_prev) / self.dt_s
        self.e_prev = e
        integral = self.integral + e * self.dt_s
        u = self.d @ (self.kp * e + self.ki * integral + self.kd * de_dt)
        lim = self.limits
        saturated_hi = u > lim.u_max_deg
        saturated_lo = u < lim.u_min_deg
        # integrate only the channels whose command is not pushed further into saturation
        push = self.d @ e
        freeze = (saturated_hi & (push > 0)) | (saturated_lo & (push < 0))
        if not np.any(freeze):
            self.integral = integral
        return u

    def _on_missing(self) -> None:
        self.e_prev = None


class BacklashInverse:
    """Backlash pre-compensator around any controller: u_servo = u + (width / 2) s.

    s in {-1, +1} is the direction of motion of the controller's command, so that at a reversal
    the servo jumps across the play of the linkage instead of creeping through it. The direction
    is read (``source``) from the command's motion since its last extreme ("command"), from the
    planned increments over the next lead_steps samples ("plan": a wrapped controller that plans
    ahead exposes ``planned_du`` (H, m)), or from the previewed reference increment lead_steps
    ahead ("reference", threshold then in mm per sample). It switches only when that motion
    exceeds the threshold (hysteresis against noise) on ``confirm_steps`` samples in a row
    (persistence: a reversal that lasts one sample, as the warm-up's band-limited excitation
    and the disturbance make them, is not jumped across the play and back). The jump is split
    by ``shaper``, parts (fraction, delay in samples) whose fractions sum to 1: e.g. a ZV
    shaper (positive parts) against the flap mode, or an overdrive pulse ((2, 0), (-1, 1))
    that drives the servo across the play faster (the dwell of the output at a reversal is
    shorter). width_deg (m,)
    or scalar: play at the servo, deg (e.g. from ``estimate_backlash_width``). The wrapped
    controller (and its model) sees only u; attributes not defined here are forwarded to it.
    The servo command u + compensation is held to the inner controller's range; its change per
    sample is bounded by ``max_step_deg``.
    """

    def __init__(
        self, inner: Controller, width_deg, threshold_deg: float = 0.3, lead_steps: int = 0,
        source: str = "command",
        shaper: tuple[tuple[float, int], ...] = ((1.0, 0),), confirm_steps: int = 1,
    ) -> None:
        self.inner = inner
        self.half_deg = 0.5 * np.broadcast_to(np.asarray(width_deg, float), (inner.m,)).copy()
        if np.any(self.half_deg < 0) or threshold_deg < 0 or lead_steps < 0:
            raise ControllerError(
                f"backlash width, threshold and lead_steps must be >= 0, found {width_deg}, "
                f"{threshold_deg}, {lead_steps}"
            )
        if confirm_steps < 1:
            raise ControllerError(f"confirm_steps must be >= 1 sample, found {confirm_steps}")
        self.confirm_steps = int(confirm_steps)
        # samples in a row on which the motion has asked for the same flip: + up, - down
        self._streak = np.zeros(inner.m)
        self.threshold_deg = float(threshold_deg)
        self.lead_steps = int(lead_steps)
        if source not in ("command", "plan", "travel", "reference"):
            raise ControllerError(
                f"source must be 'command', 'plan', 'travel' or 'reference', found {source!r}"
            )
        self.source = source
        total = sum(f for f, _ in shaper)
        if abs(total - 1.0) > 1e-9 or any(d < 0 for _, d in shaper):
            raise ControllerError(
                f"shaper fractions must sum to 1 with delays >= 0 samples, found {shaper}"
            )
        self.shaper = tuple((float(f), int(d)) for f, d in shaper)
        self._pending: list[tuple[int, np.ndarray]] = []  # (sample, compensation change)
        self._n = 0
        self._last_out: np.ndarray | None = None
        self.compensation_deg = np.zeros(inner.m)
        self.direction = np.zeros(inner.m)  # 0 until the first motion
        self.anchor = None  # command where the current direction was last confirmed

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def _travel_motion(self, plan: np.ndarray, u: np.ndarray) -> np.ndarray:
        """'travel' source: a signed motion that crosses the threshold when the planned command
        will reverse after at most threshold_deg more travel (a constant-phase lead: the
        remaining travel before an extreme of U cos(wt) is ~U phi^2 / 2 whatever w)."""
        cum = np.cumsum(plan[1:], axis=0)  # plan[0] is already in u
        flip, d = _travel_flip(self.direction, cum, self.threshold_deg, 0.2)
        big = 2.0 * self.threshold_deg + 1.0
        # flip -> report a motion beyond the threshold against d; else along d (keep)
        return np.where(flip, -d * big, np.where(self.direction == 0, cum[0], d * 0.0))

    def step(self, y, y_ref, ref_preview=None) -> np.ndarray:
        u = self.inner.step(y, y_ref, ref_preview)
        if self.inner.held and self._last_out is not None:
            return self._last_out.copy()  # missing measurement: hold the servo command too
        if self.anchor is None:
            self.anchor = u.copy()
        plan = getattr(self.inner, "planned_du", None)
        closed = getattr(self.inner, "closed", True)
        if self.source == "reference" and ref_preview is not None and closed:
            k = min(self.lead_steps, len(ref_preview) - 1)
            k = max(k, 1)
            motion = np.broadcast_to(ref_preview[k] - ref_preview[k - 1], u.shape)
        elif self.source == "plan" and plan is not None and closed:
            motion = np.asarray(plan)[: max(self.lead_steps, 1)].sum(axis=0)
        elif self.source == "travel" and plan is not None and closed:
            motion = self._travel_motion(np.asarray(plan), u)
        else:
            # motion since the last extreme of the command in the current direction
            ext = np.where(self.direction >= 0, np.maximum(self.anchor, u),
                           np.minimum(self.anchor, u))
            ext = np.where(self.direction == 0, self.anchor, ext)
            self.anchor = ext
            motion = u - ext
        want_up = (motion > self.threshold_deg) & (self.direction <= 0)
        want_down = (motion < -self.threshold_deg) & (self.direction >= 0)
        want = np.where(want_up, 1.0, np.where(want_down, -1.0, 0.0))
        # persistence: count the samples in a row asking for the same flip; flip on the
        # confirm_steps-th (1: on the first, no persistence)
        self._streak = np.where(want == 0, 0.0,
                                np.where(self._streak * want > 0, self._streak + want, want))
        confirmed = np.abs(self._streak) >= self.confirm_steps
        flip_up = want_up & confirmed
        flip_down = want_down & confirmed
        self._streak = np.where(flip_up | flip_down, 0.0, self._streak)
        new_direction = np.where(flip_up, 1.0, np.where(flip_down, -1.0, self.direction))
        change = self.half_deg * (new_direction - self.direction)
        self.direction = new_direction
        self.anchor = np.where(flip_up | flip_down, u, self.anchor)
        if np.any(change):
            # input shaping: the jump is split into delayed parts (a ZV shaper against the
            # flap mode that the impact at the end of the gap would otherwise ring, or an
            # overdrive pulse that crosses the gap faster)
            for frac, delay in self.shaper:
                self._pending.append((self._n + delay, frac * change))
        due = [c for n, c in self._pending if n <= self._n]
        self._pending = [(n, c) for n, c in self._pending if n > self._n]
        if due:
            self.compensation_deg = self.compensation_deg + np.sum(due, axis=0)
        self._n += 1
        lim = self.inner.limits
        self._last_out = np.clip(u + self.compensation_deg, lim.u_min_deg, lim.u_max_deg)
        return self._last_out.copy()

    @property
    def max_step_deg(self) -> float:
        """Bound on the servo command's change per sample, deg: the inner controller's rate
        limit plus the largest change of the compensation in one sample (the play's width
        times the shaper's summed |fractions|). The jump across the play is deliberately
        faster than the rate limit: the servo crosses the play at its own top rate (spread
        over the samples by the rate limit, the vision loop's RMS error doubled, 0.28 ->
        0.52 mm at omega 3 rad/s)."""
        jump = 2.0 * float(self.half_deg.max()) * sum(abs(f) for f, _ in self.shaper)
        return self.inner.limits.du_max_deg + jump


def _travel_flip(direction: np.ndarray, cum: np.ndarray, travel_deg: float,
                 confirm_deg: float) -> np.ndarray:
    """Channels whose plan reverses (goes back by > confirm_deg from its extreme) with at most
    travel_deg of planned motion left in the current direction before the extreme."""
    d = np.where(direction == 0, np.sign(cum[-1]), direction)
    proj = d * cum  # (H, m) planned travel in the current direction
    peak = np.maximum(proj.max(axis=0), 0.0)
    reverses = proj[-1] < peak - confirm_deg
    return reverses & (peak <= travel_deg), d


def estimate_backlash_width(
    u_up_deg: np.ndarray, z_up_mm: np.ndarray, u_down_deg: np.ndarray, z_down_mm: np.ndarray,
    gain_mm_per_deg: np.ndarray,
) -> np.ndarray:
    """Play width at the servo (m,), deg, from a staircase swept up then down.

    u_* (n, m) commands (the same steps up and down), z_* (n, p) steady displacements, K (p, m)
    the static map: width = K^+ mean(z_down - z_up) over the interior steps.
    """
    u_up, u_down = np.asarray(u_up_deg, float), np.asarray(u_down_deg, float)
    if u_up.shape != u_down.shape or not np.allclose(u_up, u_down):
        raise ControllerError("the up and down sweeps must visit the same commands")
    gap = np.asarray(z_down_mm, float) - np.asarray(z_up_mm, float)
    interior = gap[1:-1] if gap.shape[0] > 2 else gap
    return np.linalg.pinv(np.asarray(gain_mm_per_deg, float)) @ np.mean(interior, axis=0)
