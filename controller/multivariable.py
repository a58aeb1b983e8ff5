"""Multivariable IM-NDI for the whole wing: one 12 x 12 incremental model, one horizon law.

``MultivariableImndiController`` is the receding-horizon IM-NDI law of controller.horizon
(Sun et al. 2022's model, eq. 10, rolled forward H samples; the increments of all servos
chosen together so that the predicted outputs of all stations follow their previewed
references, with an increment penalty; the first applied) on the banded 12 x 12 model of
controller.banded_rls (one RLS per module on the regressor entries its neighbours can reach).
Every safeguard of the single-module law holds: the warm-up under FF with band-limited
excitation, exploration noise after it, forgetting with the covariance trace capped, the
regularised inversion (|du| bounded by |S^T e| / the least penalty whatever the model), the
servo range and rate limits (controller.base.InputLimits), a non-finite plan held.

What is new for the whole span: the forced responses are shifts of one impulse response
(the rollout is time-invariant), so the rollout runs 1 + m scenarios instead of 1 + H m; and
a module whose stations are not measured (hidden LEDs, a lost camera) is coasted on the
model's prediction for ``module_coast_samples`` samples (default 0), then held: its servos
keep their command and its stations leave the cost, while the other modules stay in closed
loop. Held at once, a module freezes where it was last measured; coasted first, its shape
drifts on the model's open-loop prediction and freezes wherever the coast ended, which its
neighbours feel through the skin (a module hidden for 2 s on the wave: the stations still
seen reach 1.8 and 2.5 x their RMS on seeds 101 and 103 with a 0.5 s coast, at most 1.41 x on
seeds 101-106 held at once and taken back as a level, controller.banded_rls). Seen again, a
held module is taken back to its reference over ``module_return_samples`` samples (default
30, 0.5 s at 60 Hz; 0: at once): its stations' targets, the reference and its preview, start
where they are measured and reach the reference linearly, so that its servos do not catch up
the whole shape the reference moved while it was held in a few samples, which its neighbours
would feel through the skin (the step's outboard module hidden over a change of shape: the
stations still seen reached 1.6-2.1 x their RMS, seeds 101-104). After every module was held
(nothing seen) the wing is taken back at once: no neighbour in closed loop is there to spare,
and a slower return only lengthens the error.

With band = 0 on a decoupled plant the law is the single-module law run on each module
(tests/controller/test_multivariable.py). Units: y in mm, u in deg. Shapes: p = m = 12.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs

from controller.banded_rls import BandedIncrementalModel
from controller.base import InputLimits
from controller.errors import ControllerError
from controller.horizon import HorizonConfig, HorizonImndiController, Policy
from controller.horizon_kernel import regularise, toeplitz_forced


class MultivariableImndiController(HorizonImndiController):
    """Horizon IM-NDI on the banded model of n_modules modules (two stations, two servos
    each; station 2k + c is driven mainly by servo 2k + c). band: modules either side whose
    servos enter a module's model (1: the skin's neighbours); module_coast_samples: samples a
    module unseen runs on the model's prediction before it is held (0: held at once);
    module_return_samples: samples a held module seen again takes to reach its reference
    (module docstring; 0: at once)."""

    impulses_at_every_step = False

    def __init__(self, n_modules: int = 6, band: int = 1, config: HorizonConfig | None = None,
                 limits: InputLimits | None = None, warmup_policy: Policy | None = None,
                 output_band: int = 1, module_coast_samples: int = 0,
                 module_return_samples: int = 30) -> None:
        cfg = config or HorizonConfig()
        p = 2 * n_modules
        model = BandedIncrementalModel(n_modules, band, cfg.window, cfg.forgetting, cfg.cov0,
                                       output_band=output_band)
        if module_coast_samples < 0 or module_return_samples < 0:
            raise ControllerError(f"module_coast_samples and module_return_samples must be >= 0,"
                                  f" found {module_coast_samples}, {module_return_samples}")
        # (before the parent's constructor, which plans once: _plan reads them)
        self.n_modules, self.band = n_modules, band
        self.module_coast_samples = int(module_coast_samples)
        self.module_return_samples = int(module_return_samples)
        self.hidden_run = np.zeros(n_modules, dtype=int)  # samples in a row a module unseen
        self._holding = False  # some module held now (held_modules.any())
        self.n_module_held = np.zeros(n_modules, dtype=int)  # samples each module was held
        self._all_missing_run = 0
        self.since_return = np.full(n_modules, np.iinfo(np.int64).max // 2)  # samples since
        # each module was seen again after being held
        super().__init__(p, p, cfg, limits, warmup_policy, model=model)
        # the base controller coasts on every sample with a station missing; this law decides
        # per module (hidden_run) and holds all when no station is seen for more than
        # module_coast_samples
        self.coast_samples = np.iinfo(np.int64).max

    @property
    def held_modules(self) -> np.ndarray:
        """(n_modules,) bool: modules held now (unseen for more than module_coast_samples)."""
        return self.hidden_run > self.module_coast_samples

    def _forced_matrix(self, forced: np.ndarray) -> np.ndarray:
        """S (H p, H m) from the responses forced by du[t]_j (m, H, p): the response to
        du[t+k] is that to du[t] delayed by k samples (block lower-triangular Toeplitz)."""
        h = self.config.horizon
        s = np.empty((h * self.p, h * self.m))
        toeplitz_forced(forced, s)
        return s

    def _note_return(self, seen: np.ndarray) -> None:
        """Count the samples since each module held was seen again (seen (n_modules,) bool),
        before hidden_run takes this sample. After a loss of every module there is no
        neighbour in closed loop to spare: the wing is taken back at once."""
        held = self.held_modules
        back = seen & held if not held.all() else np.zeros_like(held)
        self.since_return = np.where(back, 0, self.since_return + 1)

    def _compute(self, y, y_ref, ref_preview):
        if self._holding:
            self._note_return(np.ones(self.n_modules, dtype=bool))
        else:
            self.since_return += 1
        self.hidden_run[:] = 0
        self._holding = False
        self._all_missing_run = 0
        return super()._compute(y, y_ref, ref_preview)

    def _coast(self, y, y_ref, ref_preview):
        """Stations missing: the modules seen stay in closed loop, those unseen coast on the
        model, then hold; with no station seen for module_coast_samples, everything holds."""
        seen = np.isfinite(y[: self.p]).reshape(self.n_modules, 2).all(axis=1)
        self._note_return(seen)
        self.hidden_run = np.where(seen, 0, self.hidden_run + 1)
        self._holding = bool(self.held_modules.any())
        self._all_missing_run = 0 if seen.any() else self._all_missing_run + 1
        if self._all_missing_run > self.module_coast_samples:
            return None
        self.n_module_held += self.held_modules
        return super()._coast(y, y_ref, ref_preview)

    def _horizon_law(self, y, y_ref, ref_preview):
        returning = self.since_return < self.module_return_samples
        if returning.any():  # targets from where the stations are to the reference
            w = np.repeat(np.minimum(1.0, (self.since_return + 1.0) / self.module_return_samples),
                          2)
            y0 = y[: self.p]
            y_ref = y0 + w * (np.asarray(y_ref, dtype=float) - y0)
            if ref_preview is not None:
                ref_preview = y0 + w * (np.asarray(ref_preview, dtype=float) - y0)
        u_new = super()._horizon_law(y, y_ref, ref_preview)
        if self._holding:  # no exploration on held servos either
            u_new = np.where(np.repeat(self.held_modules, 2), self.u, u_new)
        return u_new

    def _plan(self, s: np.ndarray, err: np.ndarray, penalty) -> np.ndarray | None:
        """The plan of the modules in closed loop (held modules' stations out of the cost,
        their servos' increments zero): the parent's normal equations, solved by Cholesky
        (positive definite by the penalty; half the time of a general solve at H m = 96)."""
        if not self._holding:
            return self._solve(s, err, penalty)
        held = np.repeat(self.held_modules, 2)
        h = self.config.horizon
        rows = np.tile(~held, h)
        cols = np.tile(~held, h)
        plan = np.zeros(s.shape[1])
        if cols.any():
            sub = self._solve(s[np.ix_(rows, cols)], err[rows],
                              penalty if np.isscalar(penalty) else penalty[cols])
            if sub is None:
                return None
            plan[cols] = sub
        return plan

    @staticmethod
    def _solve(s: np.ndarray, err: np.ndarray, penalty) -> np.ndarray | None:
        """argmin |S du - err|^2 + sum_i penalty_i du_i^2 (penalty: a scalar or one per column
        of S) by Cholesky; None if not finite."""
        a = s.T @ s
        rhs = s.T @ err
        if not regularise(a, np.full(a.shape[0], penalty) if np.isscalar(penalty) else penalty,
                          rhs):
            return None
        # LAPACK's Cholesky (what scipy's cho_factor / cho_solve call, without their
        # wrappers' checks: a third of the step at H m = 96), given a.T: a is exactly
        # symmetric (numpy's S^T S is one triangle mirrored), so a.T holds the same bytes in
        # the Fortran order LAPACK reads, which spares the wrapper a copy
        c, info = dpotrf(a.T, lower=0, clean=0, overwrite_a=1)
        if info != 0:
            return None
        x, info = dpotrs(c, rhs, lower=0)
        return x if info == 0 else None
