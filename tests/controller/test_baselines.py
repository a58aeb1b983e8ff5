"""FF, INDI and PID baselines."""

import numpy as np
import pytest

from controller import (
    ControllerError,
    FeedForward,
    IndiController,
    InputLimits,
    PidController,
    fit_static_map,
)

from ._plants import K_STATIC, run_linear


def test_static_map_fit_recovers_gain_and_offset_with_off_diagonal():
    """Sweep with unequal commands; 0.01 mm noise: K within 1e-3 mm/deg, c within 5e-3 mm."""
    rng = np.random.default_rng(0)
    grid = np.array([[a, b] for a in np.linspace(-20, 20, 5) for b in np.linspace(-20, 20, 5)])
    y = grid @ K_STATIC.T + np.array([0.3, -0.1]) + rng.normal(0, 0.01, (25, 2))
    k, c = fit_static_map(grid, y)
    np.testing.assert_allclose(k, K_STATIC, atol=1e-3)
    np.testing.assert_allclose(c, [0.3, -0.1], atol=5e-3)
    ff = FeedForward(k, c)
    np.testing.assert_allclose(K_STATIC @ ff.command(np.array([1.0, 2.0])) + c, [1, 2], atol=0.02)


def test_static_map_fit_rejects_degenerate_sweep():
    grid = np.array([[a, a] for a in np.linspace(-20, 20, 5)])  # equal commands only
    with pytest.raises(ControllerError, match="unequal commands"):
        fit_static_map(grid, grid @ K_STATIC.T)


def test_indi_tracks_linear_plant():
    """INDI with B = 0.3 K (the plant's one-step effectiveness): RMS 0.58 mm (< 1 mm)."""
    rms, _ = run_linear(IndiController(0.3 * K_STATIC))
    assert rms < 1.0


def test_pid_tracks_and_does_not_wind_up():
    """PID tracks (RMS 0.76 mm measured); held at saturation for 2 s against an unreachable
    reference, the integrator stays bounded and the command recovers within 0.3 s."""
    rms, _ = run_linear(PidController(np.linalg.inv(K_STATIC), kp=1.0, ki=10.0))
    assert rms < 1.0
    pid = PidController(np.linalg.inv(K_STATIC), kp=1.0, ki=10.0, limits=InputLimits())
    y = np.zeros(2)
    for _ in range(120):
        pid.step(y, np.array([50.0, 50.0]))  # plant output stuck at 0
    assert np.all(np.abs(pid.u) <= 30.0)
    integral_at_sat = pid.integral.copy()
    assert np.all(np.abs(integral_at_sat) < 5.0)
    for _ in range(18):
        u = pid.step(np.array([5.0, 5.0]), np.array([0.0, 0.0]))
    assert np.all(u < 0.0)


def test_backlash_inverse_cancels_a_play_operator():
    """FF on a pure play operator of width 2 (unit gain), 3 rad/s sine of 4 mm at 60 Hz:
    W_b = 2.0 without the inverse; with it (command source, 0.05 deg threshold) W_b < 0.4
    (measured 3e-6: the plant is the inverse's own model, so the loop closes exactly)."""
    from controller import BacklashInverse, backlash_metrics

    def run(wrap):
        ff = FeedForward(np.eye(1))
        ctrl = BacklashInverse(ff, 2.0, threshold_deg=0.05) if wrap else ff
        out, ys, refs, ph = 0.0, [], [], []
        for t in range(600):
            r = 4.0 * np.sin(3.0 * t / 60.0)
            u = ctrl.step(np.array([out]), np.array([r]))[0]
            out = min(max(out, u - 1.0), u + 1.0)  # play operator, width 2
            ys.append(out)
            refs.append(r)
            ph.append(3.0 * t / 60.0)
        sel = np.array(ph) > 2 * np.pi
        return backlash_metrics(np.array(refs)[sel], np.array(ys)[sel], np.array(ph)[sel], 4.0)

    assert run(False).W_b_mm == pytest.approx(2.0, abs=0.05)
    assert run(True).W_b_mm < 0.4


def test_backlash_inverse_rejects_bad_shaper():
    with pytest.raises(ControllerError, match="shaper"):
        from controller import BacklashInverse

        BacklashInverse(FeedForward(np.eye(1)), 1.0, shaper=((0.5, 0),))


def test_backlash_inverse_overdrive_shaper_jumps_twice_then_settles():
    """Shaper ((2, 0), (-1, 1)), play width 2 (half 1): the first motion takes the compensation
    0 -> +2 -> +1; on the reversal sample it goes from +1 to +1 - 2 * 2 = -3 (overdrive), one
    sample later to -1 (the plain inverse)."""
    from controller import BacklashInverse

    ctrl = BacklashInverse(FeedForward(np.eye(1)), 2.0, threshold_deg=0.05,
                           shaper=((2.0, 0), (-1.0, 1)))
    refs = [0.0, 1.0, 2.0, 3.0, 2.0, 1.0, 0.0]
    comp = []
    for r in refs:
        u = ctrl.step(np.array([0.0]), np.array([r]))[0]
        comp.append(u - r)
    np.testing.assert_allclose(comp, [0.0, 2.0, 1.0, 1.0, -3.0, -1.0, -1.0])


def _compensation(ctrl, refs):
    """The compensation u_servo - u (deg) of a BacklashInverse around FF (unit gain) per ref."""
    return [ctrl.step(np.array([0.0]), np.array([r]))[0] - r for r in refs]


def test_backlash_inverse_persistence_ignores_a_one_sample_reversal():
    """Play width 2 (half 1), command source, threshold 0.05 deg: a command rising 0..3, one
    sample back (3 -> 2), then rising again. Without persistence the inverse jumps to -1 on the
    blip and back to +1 (two 2 deg jumps); with confirm_steps=2 it stays at +1, and a reversal
    that lasts (3 -> 2 -> 1) flips on its second sample."""
    from controller import BacklashInverse

    blip = [0.0, 1.0, 2.0, 3.0, 2.0, 3.0, 4.0]
    plain = BacklashInverse(FeedForward(np.eye(1)), 2.0, threshold_deg=0.05)
    np.testing.assert_allclose(_compensation(plain, blip), [0, 1, 1, 1, -1, 1, 1])
    held = BacklashInverse(FeedForward(np.eye(1)), 2.0, threshold_deg=0.05, confirm_steps=2)
    np.testing.assert_allclose(_compensation(held, blip), [0, 0, 1, 1, 1, 1, 1])
    lasting = BacklashInverse(FeedForward(np.eye(1)), 2.0, threshold_deg=0.05, confirm_steps=2)
    np.testing.assert_allclose(_compensation(lasting, [0.0, 1.0, 2.0, 3.0, 2.0, 1.0, 0.0]),
                               [0, 0, 1, 1, 1, -1, -1])


def test_backlash_inverse_rejects_a_persistence_below_one_sample():
    from controller import BacklashInverse

    with pytest.raises(ControllerError, match="confirm_steps must be >= 1"):
        BacklashInverse(FeedForward(np.eye(1)), 1.0, confirm_steps=0)
