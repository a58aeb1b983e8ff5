"""Controllers fed bad measurements: NaN, infinite, huge and arbitrary finite values.

Whatever the sensor sends, every command must be finite and inside the servo limits and the
rate limit, and a rejected sample must never reach the identifier.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller import (
    BacklashInverse,
    FeedForward,
    HorizonConfig,
    HorizonImndiController,
    ImndiController,
    IncrementalModel,
    IndiController,
    InputLimits,
    PidController,
)

GAIN = np.array([[0.19, 0.03], [0.02, 0.2]])
LIMITS = InputLimits(-30.0, 30.0, 400.0 / 60.0)


def _controllers(limit_mm: float):
    """Each controller of the package on module 2 (p = m = 2), its measurement gate at
    limit_mm; the horizon law also measures two neighbour stations (y has 4 entries)."""
    def horizon():
        return HorizonImndiController(2, 2, HorizonConfig(warmup_samples=5), limits=LIMITS,
                                      warmup_policy=lambda y, r, prev: np.linalg.solve(GAIN, r),
                                      extra_outputs=2)

    ctrls = {
        "ff": FeedForward(GAIN, limits=LIMITS),
        "indi": IndiController(0.3 * GAIN, limits=LIMITS),
        "pid": PidController(np.linalg.inv(GAIN), ki=8.0, limits=LIMITS),
        "imndi-paper": ImndiController(2, 2, limits=LIMITS),
        "imndi": horizon(),
    }
    backlash = BacklashInverse(horizon(), 6.0, 0.4, 3, "plan", ((2.0, 0), (-1.0, 1)))
    for c in ctrls.values():
        c.measurement_limit_mm = limit_mm
    backlash.inner.measurement_limit_mm = limit_mm
    ctrls["imndi+backlash"] = backlash
    return ctrls


VALUE = st.one_of(
    st.floats(-10.0, 10.0),  # plausible displacements, mm
    st.floats(allow_nan=False, allow_infinity=False),  # any finite double, 1e308 included
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e9]),
)
SEQUENCE = st.lists(st.lists(VALUE, min_size=4, max_size=4), min_size=1, max_size=40)


def _run(ctrl, ys) -> np.ndarray:
    n_y = ctrl.p + ctrl.n_extra
    out = []
    for k, y in enumerate(ys):
        ref = 4.0 * np.sin(0.05 * k) * np.ones(2)
        preview = np.tile(ref, (ctrl.preview_steps + 1, 1)) if ctrl.preview_steps else None
        out.append(ctrl.step(np.asarray(y[:n_y], float), ref, preview))
    return np.array(out)


def _check_commands(name: str, u: np.ndarray, limits: InputLimits, max_step_deg: float) -> None:
    assert np.isfinite(u).all(), f"{name}: non-finite command {u}"
    assert (u >= limits.u_min_deg).all() and (u <= limits.u_max_deg).all(), name
    steps = np.diff(np.vstack([np.zeros(u.shape[1]), u]), axis=0)
    assert np.abs(steps).max() <= max_step_deg + 1e-9, (
        f"{name}: a step of {np.abs(steps).max():.3g} deg > {max_step_deg:.3g} deg")


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ys=SEQUENCE, limit=st.sampled_from([50.0, math.inf]))
def test_every_command_is_finite_and_inside_the_limits_whatever_the_measurements(ys, limit):
    """Property: for any sequence of measurements (plausible, arbitrary finite, NaN, +-inf,
    1e300), with the measurement gate at 50 mm or off, every controller's every command is
    finite, inside [-30, 30] deg and moves at most 400/60 deg per sample, the backlash inverse
    at most that plus its deliberate jump across the play (max_step_deg: 6.67 + 3 x 6 deg).
    Without the guards a 1e300 sample made the horizon law send NaN commands."""
    for name, ctrl in _controllers(limit).items():
        with np.errstate(all="ignore"):  # the ungated identifiers overflow on 1e300
            u = _run(ctrl, ys)
        _check_commands(name, u, LIMITS, getattr(ctrl, "max_step_deg", LIMITS.du_max_deg))


def test_a_rejected_sample_never_updates_the_identifier():
    """A measurement beyond the gate (here 1e6 mm with the gate at 50 mm) holds the command and
    leaves Theta and the update count exactly as they were."""
    ctrl = ImndiController(2, 2, limits=LIMITS)
    ctrl.measurement_limit_mm = 50.0
    rng = np.random.default_rng(0)
    for k in range(30):
        ctrl.step(rng.normal(0.0, 1.0, 2), np.array([1.0, 1.0]) * np.sin(0.1 * k))
    theta, n, u = ctrl.model.theta.copy(), ctrl.model.n_updates, ctrl.u.copy()
    out = ctrl.step(np.array([1e6, 0.5]), np.zeros(2))
    assert ctrl.held and ctrl.n_rejected == 1
    np.testing.assert_array_equal(out, u)
    np.testing.assert_array_equal(ctrl.model.theta, theta)
    assert ctrl.model.n_updates == n
    ctrl.step(rng.normal(0.0, 1.0, 2), np.zeros(2))  # the next increment spans the gap
    assert ctrl.model.n_updates == n


def test_a_missing_neighbour_station_does_not_hold_the_tracked_loop():
    """The horizon law's extra outputs are measured only: a NaN there (a dead LED at a
    neighbour station) must not hold the command, and the tracked increments stay measured."""
    ctrl = HorizonImndiController(2, 2, HorizonConfig(warmup_samples=5), limits=LIMITS,
                                  extra_outputs=2)
    for k in range(20):
        ctrl.step(np.array([0.1 * k, 0.1 * k, 0.0, 0.0]), np.ones(2))
    y_last = ctrl.model.y_last.copy()
    ctrl.step(np.array([2.5, 2.6, np.nan, 0.0]), np.ones(2))
    assert not ctrl.held
    np.testing.assert_allclose(ctrl.model.y_last[:2], [2.5, 2.6])
    assert np.isfinite(ctrl.model.y_last).all()
    assert ctrl.model.y_last[3] == y_last[3]  # the station measured kept its (zero) increment


def _identify(outlier_sigma: float, spike_at: int | None) -> IncrementalModel:
    """RLS on a known first-order plant dy[t+1] = 0.5 dy[t] + 0.2 du[t] with small noise,
    one measurement 50 mm off at spike_at."""
    model = IncrementalModel(1, 1, 1, 0.999, 1e3, outlier_sigma=outlier_sigma)
    rng = np.random.default_rng(1)
    y, dy, u = 0.0, 0.0, 0.0
    for t in range(400):
        du = rng.normal(0.0, 1.0)
        meas = y + rng.normal(0.0, 1e-3) + (50.0 if t == spike_at else 0.0)
        model.observe(np.array([meas]))
        u += du
        model.commit_input(np.array([u]))
        dy = 0.5 * dy + 0.2 * du
        y += dy
    return model


@pytest.mark.parametrize("sigma", [6.0])
def test_the_outlier_gate_keeps_one_corrupted_sample_out_of_theta(sigma):
    """With the gate (6 running-RMS units) a single 50 mm spike at sample 200 is rejected (one
    outlier counted) and Theta ends within 1e-3 of the run without the spike; without the gate
    the spike throws F and G off by more than 0.01 for the rest of the run (gamma 0.999)."""
    clean = _identify(math.inf, None).theta
    gated = _identify(sigma, 200)
    ungated = _identify(math.inf, 200)
    assert gated.n_outliers == 1
    assert np.abs(gated.theta - clean).max() < 1e-3
    assert np.abs(ungated.theta - clean).max() > 1e-2


def test_the_outlier_gate_learns_a_real_step_after_a_few_samples():
    """A lasting step in the output is not locked out: after outlier_run (2) rejections the
    sample is taken, and the model follows the new level."""
    model = IncrementalModel(1, 1, 1, 0.999, 1e3, outlier_sigma=6.0)
    rng = np.random.default_rng(2)
    for t in range(300):
        model.observe(np.array([rng.normal(0.0, 1e-3) + (5.0 if t >= 200 else 0.0)]))
        model.commit_input(np.array([rng.normal(0.0, 1.0)]))
    assert 1 <= model.n_outliers <= 2
    assert abs(model.y_last[0] - 5.0) < 0.01


def test_the_horizon_law_coasts_on_its_model_through_a_gap_then_holds():
    """After the warm-up a missing sample runs the law on the model's own prediction (the
    command keeps following the reference, nothing is identified) for coast_samples samples in a
    row; then the command is held."""
    ctrl = HorizonImndiController(2, 2, HorizonConfig(warmup_samples=20, coast_samples=5),
                                  limits=LIMITS)
    gain = 0.2 * np.eye(2)
    x, us = np.zeros(2), []
    for k in range(60):
        ref = 3.0 * np.sin(0.2 * k) * np.ones(2)
        preview = 3.0 * np.sin(0.2 * (k + np.arange(9)))[:, None] * np.ones(2)
        y = x if not 40 <= k < 50 else np.full(2, np.nan)
        n_updates = ctrl.model.n_updates
        us.append(ctrl.step(y, ref, preview))
        if 40 <= k < 45:
            assert ctrl.coasting and not ctrl.held and ctrl.model.n_updates == n_updates
        elif 45 <= k < 50:
            assert ctrl.held and not ctrl.coasting
        x = 0.7 * x + 0.3 * gain @ us[-1]
    us = np.array(us)
    assert np.abs(np.diff(us[40:45], axis=0)).max() > 0.01  # the command moved while coasting
    np.testing.assert_array_equal(us[45:50], np.repeat(us[44:45], 5, axis=0))
    assert ctrl.n_coasted == 5 and ctrl.n_held == 5
