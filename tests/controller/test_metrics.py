"""W_b, L_b and RMS on loops with known answers (Sun et al. 2022, Fig. 8)."""

import numpy as np
import pytest

from controller import ControllerError, backlash_metrics, improvement_percent, rms_error

A = 4.0


def _sine(omega=3.0, duration=10.0, n=5001):
    t = np.linspace(0.0, duration, n)
    phase = omega * t
    return phase, A * np.sin(phase)


def _play(x, width):
    y, out = np.empty_like(x), 0.0
    for i, xi in enumerate(x):
        if xi - out > width / 2:
            out = xi - width / 2
        elif xi - out < -width / 2:
            out = xi + width / 2
        y[i] = out
    return y


@pytest.mark.parametrize("width", [0.5, 1.2, 2.5])
def test_play_operator_of_width_b_gives_w_b_equal_b(width):
    """Pure play operator, unit gain: W_b = b (measured error < 2e-3 mm at b = 1.2) and
    L_b = 2 sqrt(2) (A - b/2) (the flat tops cross the diagonal at x = A - b/2)."""
    phase, x = _sine()
    y = _play(x, width)
    steady = phase >= 2 * np.pi  # the first cycle starts from a centred play: a transient
    m = backlash_metrics(x[steady], y[steady], phase[steady], A)
    median = backlash_metrics(x[steady], y[steady], phase[steady], A, method="median")
    assert median.W_b_mm == pytest.approx(width, abs=0.01)
    assert m.W_b_mm == pytest.approx(width, abs=0.01)
    assert m.L_b_mm == pytest.approx(2 * np.sqrt(2) * (A - width / 2), abs=0.01)


@pytest.mark.parametrize("phi", [0.1, 0.3, 0.6])
def test_ellipse_with_phase_lag_gives_2a_sin_phi(phi):
    """y = A sin(wt - phi): W_b = 2 A sin(phi); the response reaches +-A, so L_b (the reach
    form of SPEC.md section 4) is the ideal 2 sqrt(2) A. Measured: W_b within 1e-4 mm, L_b
    within 6e-3 mm (smoothing flattens the tips a little)."""
    phase, x = _sine()
    m = backlash_metrics(x, A * np.sin(phase - phi), phase, A)
    assert m.W_b_mm == pytest.approx(2 * A * np.sin(phi), abs=2e-3)
    assert m.L_b_mm == pytest.approx(2 * np.sqrt(2) * A, abs=0.01)
    assert len(m.W_b_per_cycle_mm) == 4
    np.testing.assert_allclose(m.W_b_per_cycle_mm, 2 * A * np.sin(phi), atol=2e-3)


def test_noisy_near_ideal_loop_is_near_ideal():
    """Ideal tracking plus 0.05 mm noise: a raw zero-crossing count would find many crossings;
    per-cycle smoothed branches give W_b < 0.03 mm (measured 0.007) and L_b within 0.05 mm of
    2 sqrt(2) A (measured 11.287 of 11.314)."""
    phase, x = _sine()
    y = x + np.random.default_rng(0).normal(0.0, 0.05, x.size)
    m = backlash_metrics(x, y, phase, A)
    assert m.W_b_mm < 0.03
    assert m.L_b_mm == pytest.approx(2 * np.sqrt(2) * A, abs=0.05)


def test_noisy_backlash_loop_is_robust():
    """Play width 1.0 mm plus 0.1 mm noise: W_b within 0.05 mm of 1.0."""
    phase, x = _sine()
    y = _play(x, 1.0) + np.random.default_rng(1).normal(0.0, 0.1, x.size)
    m = backlash_metrics(x[phase > 2 * np.pi], y[phase > 2 * np.pi], phase[phase > 2 * np.pi], A)
    assert m.W_b_mm == pytest.approx(1.0, abs=0.05)


def test_rms_and_improvement():
    ref = np.zeros((4, 2))
    meas = np.array([[1.0, 2.0], [-1.0, -2.0], [1.0, 2.0], [-1.0, np.nan]])
    assert rms_error(ref, meas) == pytest.approx(1.5)
    assert improvement_percent(2.0, 0.5) == pytest.approx(75.0)
    with pytest.raises(ControllerError, match="baseline"):
        improvement_percent(0.0, 1.0)


def test_average_cycle_is_unbiased_on_a_thin_noisy_loop():
    """Thin loop (phase lag 0.02 rad, gain 0.99: noise-free L_b = 2 sqrt(2) 0.99 A less the
    smoothing at the tips = 11.195 mm) plus 0.08 mm noise over 8 cycles. The phase-locked
    average cycle gives 11.207 mm (seed 0: +0.012); the median of the per-cycle values is
    biased up by the noise peaks at the tips to 11.240 mm (+0.045)."""
    phase, x = _sine(duration=16.8, n=8401)
    y_clean = 0.99 * A * np.sin(phase - 0.02)
    clean = backlash_metrics(x, y_clean, phase, A)
    assert clean.L_b_mm == pytest.approx(2 * np.sqrt(2) * 0.99 * A, abs=0.02)
    y = y_clean + np.random.default_rng(0).normal(0.0, 0.08, x.size)
    m = backlash_metrics(x, y, phase, A)
    median = backlash_metrics(x, y, phase, A, method="median")
    assert abs(m.L_b_mm - clean.L_b_mm) < 0.025
    assert median.L_b_mm - clean.L_b_mm > 0.035
    assert m.W_b_mm == pytest.approx(2 * 0.99 * A * np.sin(0.02), abs=0.05)


def test_too_short_record_raises():
    phase, x = _sine(duration=1.0)
    with pytest.raises(ControllerError, match="full reference cycle"):
        backlash_metrics(x, x, phase, A)


def test_l_b_is_defined_on_a_near_ideal_loop_and_zero_when_out_of_reach():
    """y = 1.01 x crosses the diagonal only at the origin: the crossing form is undefined,
    the reach form gives the ideal 2 sqrt(2) A (the overshoot is clipped at A). A response
    offset above the whole segment reaches none of it: L_b = 0."""
    phase, x = _sine()
    assert backlash_metrics(x, 1.01 * x, phase, A).L_b_mm == pytest.approx(2 * np.sqrt(2) * A)
    assert backlash_metrics(x, 0.1 * x + 2 * A, phase, A).L_b_mm == 0.0
