"""The whole wing's incremental model with the structure its physics allows: banded by modules.

The extended incremental model of Sun et al. 2022, eq. (10), for all p = 12 stations and
m = 12 servos (controller.rls.IncrementalModel: the same regressor z_t = [Ybar[t]; Ubar[t]],
N(p+m) = 240 entries for N = 10, and the same bookkeeping of missing samples and outliers),
but a station's increment is not fitted on all of it: the skin joins a module only to its
neighbours, so the rows of module k (its two stations) are fitted by their own RLS (eqs.
15-18) on the part of z that can reach them:

    dy_k[t+1] ~= F_k Ybar_k[t] + G_k Ubar_band(k)[t]

Ybar_k: the increments of module k's own two stations over the window (N * 2); Ubar_band(k):
the input increments of the servos of modules k - band .. k + band (N * 2 (2 band + 1) at
most). With band = 0 each block is exactly the single-module model (controller.rls with p = m
= 2), entry for entry in the same order; with band = 1 the block of an inner module has
N (2 + 6) = 80 parameters per output instead of 240. ``theta`` is the (N(p+m), p) matrix of
the whole model, zero outside the band, so that a controller predicts with ``z @ theta`` as
on the full model; it is written from the blocks after each update (the blocks are the
estimator's state: replace those, not ``theta``).

A station seen again after a gap (its samples filled with the model's prediction meanwhile)
is taken back as a level, not as one sample's increment: the increment shifted in for it is
the model's prediction and its last output moves to the measurement, so that the gap's
accumulated residual (mm, after a module hidden for 2 s) neither kicks its block's estimate
nor runs through its neighbours' regressors as if the station had jumped in one sample.

Units: y in mm, u in deg. Shapes: p = m = 2 n_modules.
"""

from __future__ import annotations

import numpy as np

from controller.banded_rls_kernel import update_blocks
from controller.errors import ControllerError
from controller.rls import IncrementalModel


class BandedIncrementalModel(IncrementalModel):
    """Eq. (10) for n_modules modules of two stations and two servos each, one RLS per module
    on the regressor entries of its own stations and the servos within ``band`` modules.

    window N, forgetting gamma, cov0 (Cov0 = cov0 I per block) and cov_trace_cap (per block:
    trace(Cov) <= cap trace(Cov0)) as in IncrementalModel; theta0 default F0 = G0 = [I, 0].
    """

    def __init__(self, n_modules: int, band: int, window: int, forgetting: float, cov0: float,
                 cov_trace_cap: float = 1.0, output_band: int = 0, **outliers) -> None:
        if n_modules < 1 or band < 0:
            raise ControllerError(f"need n_modules >= 1 and band >= 0, found {n_modules},"
                                  f" {band}")
        p = 2 * n_modules
        super().__init__(p, p, window, forgetting, cov0, cov_trace_cap=cov_trace_cap,
                         **outliers)
        self.n_modules, self.band = n_modules, band
        self._q = self._q_diag = None  # the blocks hold the covariances
        self._missing = np.zeros(p, dtype=bool)  # outputs filled by the prediction last sample
        block_rows, block_outputs = [], []
        for k in range(n_modules):
            servos = np.arange(2 * max(k - band, 0), 2 * min(k + band + 1, n_modules))
            seen = np.arange(2 * max(k - output_band, 0), 2 * min(k + output_band + 1, n_modules))
            block_rows.append(np.concatenate(
                [i * p + seen for i in range(window)]
                + [self.n_y + i * p + servos for i in range(window)]))
            block_outputs.append(np.arange(2 * k, 2 * k + 2))
        # the blocks' state, padded to the largest block (controller.banded_rls_kernel)
        n_max = max(r.size for r in block_rows)
        self._rows = np.zeros((n_modules, n_max), dtype=np.int64)
        self._n_rows = np.array([r.size for r in block_rows], dtype=np.int64)
        self._outputs = np.array(block_outputs, dtype=np.int64)
        self._q_all = np.zeros((n_modules, n_max, n_max))
        self._theta_all = np.zeros((n_modules, n_max, 2))
        self._scales = np.full(n_modules, float(cov0))
        self._trace_max = float(cov_trace_cap) * self._n_rows * float(cov0)
        self.blocks = []
        for k, (rows, own) in enumerate(zip(block_rows, block_outputs, strict=True)):
            n = rows.size
            self._rows[k, :n] = rows
            self._q_all[k, :n, :n] = np.eye(n)
            self._theta_all[k, :n] = self.theta[np.ix_(rows, own)]
            self.blocks.append(_Block(self, k, rows, own))

    @property
    def cov(self) -> np.ndarray:
        """Covariance of the whole model (n, n): the blocks' where their regressors meet (a
        block's rows share one covariance; entries between blocks are not defined, NaN)."""
        out = np.full((self.n, self.n), np.nan)
        for b in self.blocks:
            out[np.ix_(b.rows, b.rows)] = b.scale * b.q
        return out

    @property
    def n_parameters(self) -> int:
        """Free parameters of the model (all blocks' entries)."""
        return sum(b.theta.size for b in self.blocks)

    def observe(self, y: np.ndarray, identify: bool = True) -> np.ndarray:
        """IncrementalModel.observe, the stations seen again after a gap re-based (module
        docstring)."""
        y = np.asarray(y, dtype=float)
        seen = np.isfinite(y)
        back = seen & self._missing
        if back.any() and self.y_last is not None and self._z_ready:
            self.y_last = np.where(back, y - self.z @ self.theta, self.y_last)
        self._missing = ~seen
        return super().observe(y, identify)

    def _update(self, target: np.ndarray) -> np.ndarray:
        """One RLS step (eqs. 15-18) per module block on its part of z; Theta refreshed. A
        block whose update would overflow skips the sample (its eps NaN); the others learn."""
        eps = np.empty(self.p)
        self.n_non_finite += update_blocks(
            self._q_all, self._theta_all, self._scales, self._trace_max, self._rows,
            self._n_rows, self._outputs, self.z, np.asarray(target, dtype=float),
            float(self.forgetting), self.theta, eps)
        self.n_updates += 1
        self.last_eps = eps
        return eps


class _Block:
    """Module k's RLS, a view of the model's padded block state: rows (n_k,) of z it reads,
    outputs (2,) it predicts, theta (n_k, 2), Cov = scale Q (Q (n_k, n_k), symmetric)."""

    def __init__(self, model: BandedIncrementalModel, k: int, rows, outputs):
        self._model, self._k = model, k
        self.rows, self.outputs = rows, outputs
        self.index = np.ix_(rows, outputs)

    @property
    def theta(self) -> np.ndarray:
        return self._model._theta_all[self._k, : self.rows.size]

    @property
    def q(self) -> np.ndarray:
        n = self.rows.size
        return self._model._q_all[self._k, :n, :n]

    @property
    def scale(self) -> float:
        return float(self._model._scales[self._k])
