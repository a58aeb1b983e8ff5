"""IM-NDI, literal (eq. 23) and receding-horizon, on a known linear plant; bad input."""

import numpy as np
import pytest

from controller import (
    ControllerError,
    FeedForward,
    HorizonConfig,
    HorizonImndiController,
    ImndiConfig,
    ImndiController,
    bound_effectiveness,
    safe_inverse_solve,
)

from ._plants import K_STATIC, run_linear


@pytest.mark.slow
def test_literal_imndi_tracks_known_linear_plant():
    """Paper defaults (N = 50, gamma = 0.99995, kp = 22.5, kd = 1.5) on a first-order 2x2 plant:
    RMS error 0.363 mm on a 4 mm, 3 rad/s sine (the designed error dynamics kp dt = 0.375 lag it);
    FF with the exact static map gives 0.471. A wrong sign or block of G gives > 2 mm."""
    rms, u = run_linear(ImndiController(config=ImndiConfig(seed=1)))
    ff_rms, _ = run_linear(FeedForward(K_STATIC))
    assert rms < 0.42
    assert rms < ff_rms
    assert np.abs(u).max() < 30.0


def test_literal_imndi_identifies_the_effectiveness():
    """After 1200 samples G11 is close to the plant's (1 - a) K = 0.3 K (within 0.01 mm/deg)."""
    ctrl = ImndiController(config=ImndiConfig(seed=2, exploration_std_deg=0.2))
    run_linear(ctrl)
    g11 = ctrl.model.G[:, :2]
    np.testing.assert_allclose(g11, 0.3 * K_STATIC, atol=0.01)


@pytest.mark.medium
def test_horizon_imndi_tracks_known_linear_plant_with_preview():
    """Receding-horizon IM-NDI (H = 8, preview): RMS 0.003 mm on the same plant (vs FF 0.47)."""
    rms, _ = run_linear(HorizonImndiController(config=HorizonConfig(warmup_samples=0)))
    assert rms < 0.02


def test_horizon_warmup_uses_the_policy_then_closes():
    ff = FeedForward(K_STATIC)
    ctrl = HorizonImndiController(
        config=HorizonConfig(warmup_samples=60, exploration_std_deg=0.0),
        warmup_policy=lambda y, r, prev: ff.command(r),
    )
    y_ref = np.array([1.0, -1.0])
    u = ctrl.step(np.zeros(2), y_ref)
    np.testing.assert_allclose(u, np.clip(ff.command(y_ref), -400 / 60, 400 / 60))
    assert not ctrl.closed
    rms, _ = run_linear(ctrl)
    assert ctrl.closed and rms < 0.05


@pytest.mark.parametrize("make", [ImndiController, HorizonImndiController])
def test_nan_measurement_holds_last_command_and_flags(make):
    ctrl = make()
    u1 = ctrl.step(np.array([0.1, 0.2]), np.array([1.0, 1.0]))
    u2 = ctrl.step(np.array([np.nan, 0.2]), np.array([2.0, 2.0]))
    np.testing.assert_array_equal(u1, u2)
    assert ctrl.held and ctrl.n_held == 1
    ctrl.step(np.array([0.1, 0.2]), np.array([1.0, 1.0]))
    assert not ctrl.held


def test_tracking_survives_dropped_samples():
    """Every 7th sample missing: still tracks (RMS 0.37 mm measured with drops, < 0.6 mm)."""
    rms, _ = run_linear(ImndiController(config=ImndiConfig(seed=3)), nan_every=7)
    assert rms < 0.6


def test_singular_g11_never_gives_unbounded_command():
    """G11 = 0 and G11 singular: |du| <= |v| / sigma_min, then the rate limit."""
    v = np.array([1.0, -2.0])
    for g in (np.zeros((2, 2)), np.array([[1.0, 1.0], [1.0, 1.0]]) * 1e-9):
        du = safe_inverse_solve(g, v, 0.02)
        assert np.all(np.isfinite(du)) and np.linalg.norm(du) <= np.linalg.norm(v) / 0.02 + 1e-9
    ctrl = ImndiController()
    ctrl.model.theta[:] = 0.0
    u = ctrl.step(np.array([3.0, -3.0]), np.zeros(2))
    assert np.all(np.abs(u) <= ctrl.limits.du_max_deg + 1e-12)


def test_bound_is_sign_preserving():
    g = np.array([[-0.001, 0.0005], [0.0, 0.3]])
    b = bound_effectiveness(g, np.array([[0.02, 0.0], [0.0, 0.02]]))
    np.testing.assert_allclose(b, [[-0.02, 0.0005], [0.0, 0.3]])


def test_bad_input_raises():
    ctrl = ImndiController()
    with pytest.raises(ControllerError, match=r"shape \(2,\)"):
        ctrl.step(np.zeros(3), np.zeros(2))
    with pytest.raises(ControllerError, match="y_ref must be finite"):
        ctrl.step(np.zeros(2), np.array([np.nan, 0.0]))
    with pytest.raises(ControllerError, match="g11_min"):
        ImndiConfig(g11_min_mm_per_deg=0.0)
    with pytest.raises(ControllerError, match="horizon"):
        HorizonConfig(horizon=0)
