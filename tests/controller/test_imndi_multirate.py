"""The literal law's options: the two readings of the derivative term (kd_form) and the paper's
multi-rate host (host_rate_hz, rls_on). SPEC.md section 5, Sun et al. 2022 eqs. (20)-(23)."""

import numpy as np
import pytest

from controller import (
    ControllerError,
    ImndiConfig,
    ImndiController,
    InputLimits,
    error_dynamics_roots,
)

from ._plants import K_STATIC, reference, run_linear

A = 0.7  # the test plant's pole: x[t+1] = a x[t] + (1 - a) K u[t]


def test_explicit_reading_has_a_root_outside_the_unit_circle_for_kd_above_one():
    """SPEC.md: kd = 1.5, kp = 22.5 at 60 Hz gives roots 0.86 and -1.74 (product -kd); at 500 Hz
    0.98 and -1.53. The implicit reading gives one root 1 - kp dt / (1 + kd) = 0.85 / 0.982."""
    r60 = np.sort(error_dynamics_roots(22.5, 1.5, 1 / 60).real)
    np.testing.assert_allclose(r60, [-1.738, 0.863], atol=2e-3)
    np.testing.assert_allclose(np.prod(r60), -1.5, rtol=1e-12)
    r500 = np.sort(error_dynamics_roots(22.5, 1.5, 1 / 500).real)
    np.testing.assert_allclose(r500, [-1.527, 0.982], atol=2e-3)
    np.testing.assert_allclose(error_dynamics_roots(22.5, 1.5, 1 / 60, "implicit"), [0.85])
    assert np.all(np.abs(error_dynamics_roots(22.5, 0.5, 1 / 60)) < 1.0)  # kd < 1: stable
    with pytest.raises(ControllerError, match="kd_form"):
        error_dynamics_roots(22.5, 1.5, 1 / 60, "printed")


def _exact_model(ctrl: ImndiController) -> ImndiController:
    """Theta of the test plant, exactly (dy[t+1] = a dy[t] + (1 - a) K du[t]), RLS off."""
    theta = ctrl.model.theta
    theta[:] = 0.0
    theta[0:2, 0:2] = A * np.eye(2)  # F's first block, transposed
    n_y = ctrl.model.n_y
    theta[n_y : n_y + 2, :] = ((1 - A) * K_STATIC).T  # G11^T
    return ctrl


def _du_alternation(u: np.ndarray) -> float:
    """Share of samples whose increment changes sign (a period-2 limit cycle gives ~1)."""
    du = np.diff(u[len(u) // 2 :], axis=0)
    return float(np.mean(np.signbit(du[1:]) != np.signbit(du[:-1])))


def test_with_an_exact_model_the_explicit_reading_diverges_and_the_implicit_tracks():
    """Exact model, no identification, no exploration: the loop is the error recurrence itself.
    Without limits the explicit reading's -1.74 root diverges (RMS 2e10 mm in 300 samples); the
    implicit one tracks (RMS 0.047 mm). With the servos' rate limit (400 deg/s) the explicit
    reading rides a period-2 limit cycle at the Nyquist rate (du alternates sign on 100 % of
    samples, RMS 0.36 mm); the implicit one alternates on 1.7 % (RMS 0.045 mm)."""
    free = InputLimits(-1e12, 1e12, 1e12)
    runs = {}
    for form in ("explicit", "implicit"):
        cfg = ImndiConfig(kd_form=form, exploration_std_deg=0.0, identify_after_samples=10**9,
                          window=5)
        with np.errstate(all="ignore"):
            runs[form, "free"] = run_linear(_exact_model(ImndiController(config=cfg, limits=free)),
                                            n=300, a=A)
        runs[form, "servo"] = run_linear(_exact_model(ImndiController(config=cfg)), n=600, a=A)
    assert not runs["explicit", "free"][0] < 1e6  # diverged (or overflowed to inf / nan)
    assert runs["implicit", "free"][0] < 0.1
    assert _du_alternation(runs["explicit", "servo"][1]) > 0.9
    assert _du_alternation(runs["implicit", "servo"][1]) < 0.2
    assert runs["implicit", "servo"][0] < 0.1


def test_host_rate_equal_to_the_link_rate_is_the_single_rate_law():
    """host_rate_hz = 60 over 60 Hz samples: one host step per sample, the same commands bit for
    bit as the plain law (the multi-rate path adds nothing of its own)."""
    plain = ImndiController(config=ImndiConfig(seed=3, window=10))
    host = ImndiController(config=ImndiConfig(seed=3, window=10, host_rate_hz=60.0))
    _, u_plain = run_linear(plain, n=300)
    _, u_host = run_linear(host, n=300)
    np.testing.assert_array_equal(u_plain, u_host)


@pytest.mark.parametrize("rls_on, per_sample", [("every", 500 / 60), ("fresh", 1.0)])
def test_host_steps_and_rls_updates_per_link_sample(rls_on, per_sample):
    """At 500 Hz over 60 Hz: 8 or 9 host steps per sample, 500 in 60 samples; RLS updates on
    every host step (8.33 per sample) or once per fresh sample; commands within the limits."""
    ctrl = ImndiController(config=ImndiConfig(seed=4, host_rate_hz=500.0, rls_on=rls_on))
    assert ctrl.preview_steps == 1
    steps = [ctrl._host_steps_now() for _ in range(60)]
    assert set(steps) == {8, 9} and sum(steps) == 500
    ctrl = ImndiController(config=ImndiConfig(seed=4, window=10, host_rate_hz=500.0,
                                              rls_on=rls_on))
    n = 240
    _, u = run_linear(ctrl, n=n, a=A)
    updates_per_sample = ctrl.model.n_updates / n
    assert abs(updates_per_sample - per_sample) < 0.1
    assert np.all(np.abs(u) <= 30.0) and np.all(np.abs(np.diff(u, axis=0)) <= 400 / 60 + 1e-9)


def test_host_rate_interpolates_the_reference_and_holds_on_a_missing_sample():
    """The host steps of one period follow the previewed reference ramp; a NaN sample holds the
    command (and the host's), advancing the host clock."""
    ctrl = ImndiController(config=ImndiConfig(seed=5, host_rate_hz=500.0))
    preview = np.array([reference(0.0), reference(1 / 60)])
    ctrl.step(np.zeros(2), reference(0.0), preview)
    refs = np.array(ctrl._host_refs)
    assert refs.shape == (8, 2)
    np.testing.assert_allclose(refs[-1], reference(0.0) + 7 / 8 * (preview[1] - preview[0]))
    u = ctrl.step(np.full(2, np.nan), reference(1 / 60), preview)
    assert ctrl.held and np.array_equal(u, ctrl.u) and np.array_equal(ctrl._host_u, ctrl.u)
    assert ctrl._n_link == 2


def test_bad_options_are_refused():
    with pytest.raises(ControllerError, match="kd_form"):
        ImndiConfig(kd_form="printed")
    with pytest.raises(ControllerError, match="rls_on"):
        ImndiConfig(rls_on="sometimes")
    with pytest.raises(ControllerError, match="host_rate_hz"):
        ImndiConfig(host_rate_hz=30.0)
