"""What the measured-only outputs do while the measurements are missing: an AR forecast.

The extra outputs of a horizon law (e.g. the neighbouring stations, driven by a disturbance the
controller does not know) carry the disturbance into the tracked ones through the model
(controller.horizon). While every measurement is missing the identified incremental model rolls
them forward on its own, and its rows for them, identified with the rest, lose the disturbance
within a few samples. ``ArForecast`` keeps the last ``window`` levels of those outputs (one per
control sample, measured or filled) and, when a gap starts, fits to each an autoregressive model
of order ``order`` with a constant (least squares on the levels):
    y[t] ~= a_1 y[t-1] + ... + a_k y[t-k] + c
then forecasts it one sample at a time from its own forecasts while the gap lasts. A periodic
load (a few sinusoids through servos and a skin) is what such a model reproduces; each forecast
is held inside the window's range widened by ``margin`` of its span, so that an AR fit whose roots
leave the unit circle cannot run away.

Units: y in mm. Shapes: n outputs; history (window, n).
"""

from __future__ import annotations

import numpy as np

from controller.errors import ControllerError


class ArForecast:
    """Per-output AR(order) forecast of n outputs over a gap in their measurements."""

    def __init__(self, n: int, order: int = 12, window: int = 240, margin: float = 0.25) -> None:
        if not (n >= 1 and order >= 1 and window >= 4 * (order + 1) and margin >= 0):
            raise ControllerError(
                f"need n >= 1, order >= 1, window >= 4 (order + 1) and margin >= 0, found {n},"
                f" {order}, {window}, {margin}")
        self.n, self.order, self.window, self.margin = int(n), int(order), int(window), margin
        self._history = np.full((self.window, self.n), np.nan)  # oldest first
        self._count = 0
        self._coef: np.ndarray | None = None  # (order + 1, n): a_1 .. a_k, c per output
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None

    def record(self, y: np.ndarray) -> None:
        """The outputs' levels at this control sample (n,), mm (measured or filled)."""
        self._history[:-1] = self._history[1:]
        self._history[-1] = y
        self._count += 1

    def start_gap(self) -> bool:
        """Fit the AR models on the history; False (no forecast) while it is not full and finite."""
        self._coef = None
        h = self._history
        if self._count < self.window or not np.isfinite(h).all():
            return False
        k = self.order
        coef = np.empty((k + 1, self.n))
        for c in range(self.n):
            col = h[:, c]
            # rows t = k .. window-1: [y[t-1], ..., y[t-k], 1] -> y[t]
            lagged = np.column_stack([col[k - i - 1 : self.window - i - 1] for i in range(k)]
                                     + [np.ones(self.window - k)])
            coef[:, c] = np.linalg.lstsq(lagged, col[k:], rcond=None)[0]
        lo, hi = h.min(axis=0), h.max(axis=0)
        pad = self.margin * (hi - lo)
        self._coef, self._bounds = coef, (lo - pad, hi + pad)
        return True

    def forecast(self) -> np.ndarray | None:
        """The next sample's levels (n,), mm, from the last ``order`` recorded ones (None
        without a fit: call start_gap first). Record it to forecast the one after."""
        if self._coef is None:
            return None
        lags = self._history[::-1][: self.order]  # y[t-1], ..., y[t-k]
        y = np.einsum("kn,kn->n", self._coef[:-1], lags) + self._coef[-1]
        return np.clip(y, *self._bounds)
