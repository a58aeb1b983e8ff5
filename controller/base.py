"""What every controller here shares: limits on the command and the NaN-hold rule.

Interface of all controllers: ``step(y, y_ref, ref_preview=None) -> u`` with
y (p + n_extra,) measured outputs, mm (NaN = not measured; the first p are tracked, the
n_extra others are measured only, e.g. neighbouring stations);
y_ref (p,) reference at the control instant, mm;
ref_preview (H+1, p) optional, the reference at the measurement times of samples t .. t+H, mm
(only previewing controllers read it); u (m,) servo command, deg.
After each step, ``held`` says whether the command was held because y was missing.

Bad measurements (a faulty sensor, a corrupted packet): an entry of y that is NaN, infinite or
beyond ``measurement_limit_mm`` in magnitude is rejected (taken as not measured). A rejected
tracked output holds the command and is never fed to an identifier; a rejected extra output
reaches ``_compute`` as NaN. A law that returns a non-finite command holds the last one. Every
command leaves ``step`` inside the servo limits and the rate limit (``InputLimits.apply``).
Missing samples: a controller with a model may coast (``_coast``: the law on the model's own
prediction, nothing identified) for up to ``coast_samples`` samples in a row, then it holds;
``coasting`` / ``held`` say which, ``n_coasted`` / ``n_held`` count them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.errors import ControllerError


@dataclass(frozen=True)
class InputLimits:
    """Servo command limits: u in [u_min_deg, u_max_deg], |du| <= du_max_deg per sample."""

    u_min_deg: float = -30.0
    u_max_deg: float = 30.0
    du_max_deg: float = 400.0 / 60.0  # 400 deg/s servo rate at the 60 Hz link

    def __post_init__(self) -> None:
        if not self.u_min_deg < self.u_max_deg:
            raise ControllerError(
                f"u_min_deg must be < u_max_deg, found {self.u_min_deg} >= {self.u_max_deg}"
            )
        if not self.du_max_deg > 0:
            raise ControllerError(f"du_max_deg must be > 0, found {self.du_max_deg}")

    def apply(self, u_prev: np.ndarray, u_new: np.ndarray) -> np.ndarray:
        """Rate-limit then saturate u_new (m,) relative to u_prev (m,); deg."""
        # on Python floats (m is a few servos, where a numpy call costs more than its
        # arithmetic): the same operations as np.minimum/np.maximum, NaN propagates
        d_max, lo, hi = self.du_max_deg, self.u_min_deg, self.u_max_deg
        return np.array([
            min(max(up + min(max(un - up, -d_max), d_max), lo), hi)
            for up, un in zip(np.asarray(u_prev, dtype=float).tolist(),
                              np.asarray(u_new, dtype=float).tolist(), strict=True)
        ])


def check_vector(name: str, value: np.ndarray, size: int, allow_nan: bool = False) -> np.ndarray:
    """Return value as a float (size,) array or raise ControllerError naming the problem."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise ControllerError(f"{name} must have shape ({size},), found {arr.shape}")
    if not allow_nan and not math.isfinite(sum(arr.tolist())):
        raise ControllerError(f"{name} must be finite, found {arr}")
    return arr


class Controller:
    """Base: rejects bad measurements, holds the last command when a tracked output is
    missing, counts holds."""

    p: int
    m: int
    preview_steps: int = 0
    n_extra: int = 0  # extra measured outputs after the p tracked ones (y has p + n_extra)
    # |y| beyond this is not a measurement of the plant (rejected like NaN); set it from the
    # plant's range (math.inf: every finite value is taken)
    measurement_limit_mm: float = math.inf
    coast_samples: int = 0  # missing samples in a row run on the model's prediction (0: hold)

    def __init__(self, p: int, m: int, limits: InputLimits | None = None) -> None:
        self.p, self.m = int(p), int(m)
        self.limits = limits or InputLimits()
        self.u = np.zeros(self.m)
        self.held = False
        self.n_held = 0
        self.n_rejected = 0  # samples with an entry rejected as implausible (not NaN)
        self.n_coasted = 0
        self.coasting = False
        self._missing_run = 0  # tracked outputs missing in the samples up to now, in a row
        self.n_bad_commands = 0  # non-finite commands of the law, replaced by the last one

    def step(
        self, y: np.ndarray, y_ref: np.ndarray, ref_preview: np.ndarray | None = None
    ) -> np.ndarray:
        """One control sample: y (p,) mm (NaN = missing), y_ref (p,) mm -> u (m,) deg."""
        y = check_vector("y", y, self.p + self.n_extra, allow_nan=True)
        y_ref = check_vector("y_ref", y_ref, self.p)
        if ref_preview is not None:
            ref_preview = np.asarray(ref_preview, dtype=float)
            if ref_preview.ndim != 2 or ref_preview.shape[1] != self.p:
                raise ControllerError(
                    f"ref_preview must have shape (H+1, {self.p}), found {ref_preview.shape}"
                )
        values = y.tolist()
        self.coasting = False
        if not math.isfinite(sum(values)) or max(map(abs, values)) > self.measurement_limit_mm:
            y = self._screen(y)
            if not np.isfinite(y[: self.p]).all():
                coast = self._missing_run < self.coast_samples
                self._missing_run += 1
                u_new = self._coast(y, y_ref, ref_preview) if coast else None
                self.held = u_new is None
                if self.held:
                    self.n_held += 1
                    self._on_missing()
                    return self.u.copy()
                self.coasting = True
                self.n_coasted += 1
                return self._commit(u_new)
        self._missing_run = 0
        self.held = False
        return self._commit(self._compute(y, y_ref, ref_preview))

    def _commit(self, u_new) -> np.ndarray:
        """Take the law's command: a non-finite one holds the last; limits; hooks."""
        u_new = np.asarray(u_new, dtype=float)
        if not math.isfinite(sum(u_new.tolist())):
            self.n_bad_commands += 1
            u_new = self.u
        self.u = self.limits.apply(self.u, u_new)
        self._after_commit()
        return self.u.copy()

    def _screen(self, y: np.ndarray) -> np.ndarray:
        """y with NaN in place of every entry that is not a plausible measurement."""
        with np.errstate(invalid="ignore"):
            implausible = np.isfinite(y) & (np.abs(y) > self.measurement_limit_mm)
        if implausible.any():
            self.n_rejected += 1
        return np.where(np.isfinite(y) & ~implausible, y, np.nan)

    # hooks
    def _compute(self, y, y_ref, ref_preview) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _on_missing(self) -> None:
        pass

    def _coast(self, y, y_ref, ref_preview) -> np.ndarray | None:
        """The command on a missing sample from the controller's own prediction, or None to
        hold (the default)."""
        return None

    def _after_commit(self) -> None:
        pass
