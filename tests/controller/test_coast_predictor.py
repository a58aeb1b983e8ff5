"""The AR forecast of the measured-only outputs over a gap (controller.coast_predictor) and the
horizon law coasting on it."""

import numpy as np
import pytest

from controller import HorizonConfig, HorizonImndiController, InputLimits
from controller.coast_predictor import ArForecast
from controller.errors import ControllerError

DT = 1.0 / 60.0


def _load(k: np.ndarray) -> np.ndarray:
    """Two neighbour stations driven like the loop's disturbance (5 and 10 rad/s), mm."""
    t = k * DT
    return np.c_[3.0 * np.sin(5.0 * t), 4.0 * np.sin(10.0 * t + np.pi / 2) + 0.5]


def test_the_forecast_follows_a_periodic_load_over_a_half_second_gap():
    """Claim: over 30 samples (0.5 s at 60 Hz) of a gap, the AR(12) forecast fitted on 4 s of
    two sinusoids with 0.05 mm of noise stays within 0.3 mm RMS of the truth, under a tenth of
    the error of holding the last value."""
    rng = np.random.default_rng(3)
    f = ArForecast(2)
    k = np.arange(600)
    y = _load(k) + rng.normal(0.0, 0.05, (600, 2))
    for row in y[:500]:
        f.record(row)
    assert f.start_gap()
    ahead = []
    for _ in range(30):
        ahead.append(f.forecast())
        f.record(ahead[-1])
    err = np.sqrt(np.mean((np.array(ahead) - _load(k[500:530])) ** 2))
    hold = np.sqrt(np.mean((y[499] - _load(k[500:530])) ** 2))
    assert err < 0.3 and err < 0.1 * hold, (err, hold)


def test_the_forecast_stays_inside_the_windows_range_and_needs_a_full_window():
    """A history too short gives no forecast; a forecast never leaves the window's range
    widened by margin of its span, even from a fit whose roots leave the unit circle."""
    f = ArForecast(1, order=2, window=40, margin=0.25)
    for v in range(39):
        f.record(np.array([1.1 ** v]))
    assert not f.start_gap() and f.forecast() is None
    f.record(np.array([1.1 ** 39]))
    assert f.start_gap()
    lo, hi = 1.0, 1.1 ** 39
    for _ in range(100):
        y = f.forecast()
        assert lo - 0.25 * (hi - lo) <= y[0] <= hi + 0.25 * (hi - lo)
        f.record(y)
    with pytest.raises(ControllerError, match="window"):
        ArForecast(1, order=12, window=20)


def _run(order: int, gap: range) -> tuple[HorizonImndiController, np.ndarray]:
    """The horizon law on a 2x2 plant whose tracked outputs are pushed by two neighbours
    driven by a load the law does not know; y is all NaN over gap. Returns the controller
    and the neighbour levels its model held at each sample (n, 2)."""
    ctrl = HorizonImndiController(
        2, 2, HorizonConfig(warmup_samples=60, coast_forecast_order=order, seed=1),
        limits=InputLimits(-30.0, 30.0, 400.0 / 60.0),
        warmup_policy=lambda y, r, prev: 5.0 * r, extra_outputs=2)
    x, held = np.zeros(2), []
    rng = np.random.default_rng(0)
    for k in range(gap.stop + 5):
        nb = _load(np.array([k]))[0]
        y = np.r_[x, nb] + rng.normal(0.0, 0.01, 4)
        if k in gap:
            y[:] = np.nan
        ref = np.full(2, np.sin(0.05 * k))
        u = ctrl.step(y, ref, np.tile(ref, (9, 1)))
        held.append(ctrl.model.y_last[2:].copy())
        x = 0.8 * x + 0.2 * (0.2 * u + 0.05 * nb)
    return ctrl, np.array(held)


@pytest.mark.medium
def test_the_horizon_law_coasts_on_the_forecast_and_identifies_nothing_from_it():
    """Claim: through a 30-sample gap the model's neighbour levels stay within 0.05 mm RMS of
    the true load with the forecast, under a quarter of their error when the model rolls them
    forward alone (order 0; measured 0.004 against 0.15 mm); no update is made in the gap or
    on the sample after it."""
    gap = range(400, 430)
    errs = {}
    for order in (12, 0):
        ctrl, held = _run(order, gap)
        truth = _load(np.arange(gap.start, gap.stop))
        errs[order] = float(np.sqrt(np.mean((held[gap.start : gap.stop] - truth) ** 2)))
    assert errs[12] < 0.05 and errs[12] < 0.25 * errs[0], errs
    ctrl = HorizonImndiController(
        2, 2, HorizonConfig(warmup_samples=60, seed=1), extra_outputs=2,
        warmup_policy=lambda y, r, prev: 5.0 * r)
    updates = []
    for k in range(300):
        y = np.r_[np.zeros(2), _load(np.array([k]))[0]]
        if 260 <= k < 270:
            y[:] = np.nan
        ctrl.step(y, np.zeros(2))
        updates.append(ctrl.model.n_updates)
    assert updates[258] < updates[259]  # identifying before the gap
    assert updates[259] == updates[269] == updates[270]  # nothing in it nor on the sample after
