"""RLS identifier of the extended incremental model (Sun et al. 2022, eqs. 10, 15-18)."""

import numpy as np
import pytest

from controller import ControllerError, IncrementalModel, rls_update


def _simulate_arx(theta_true, n_steps, rng, noise_mm=1e-3, window=2, p=2, m=2):
    """Drive a known incremental model with random increments; return (est model, truth)."""
    truth = IncrementalModel(p, m, window, 1.0, 1.0, theta0=theta_true)
    est = IncrementalModel(p, m, window, 1.0, 1e3)
    y, u = np.zeros(p), np.zeros(m)
    for _ in range(n_steps):
        est.observe(y)
        truth.observe(y, identify=False)
        u = u + rng.normal(0.0, 1.0, m)
        est.commit_input(u)
        truth.commit_input(u)
        y = y + truth.predict() + rng.normal(0.0, noise_mm, p)
    return est, truth


def test_rls_recovers_known_arx_system():
    """A stable 2x2 incremental model, N = 2, 2000 samples, 1e-3 mm noise.

    Measured max |Theta_est - Theta_true| = 4.3e-4 (entries ~0.2); a wrong regressor layout
    or update sign gives errors ~0.1 or divergence.
    """
    rng = np.random.default_rng(1)
    theta = rng.normal(0.0, 0.2, (8, 2))
    theta[:4] *= 0.5
    est, _ = _simulate_arx(theta, 2000, rng)
    assert np.max(np.abs(est.theta - theta)) < 3e-3
    assert est.n_updates == 1999


def test_rls_matches_batch_least_squares():
    """Without forgetting and with a huge Cov0, RLS equals batch least squares (to 1e-6)."""
    rng = np.random.default_rng(2)
    n, p, k = 6, 2, 300
    z = rng.normal(size=(k, n))
    theta_true = rng.normal(size=(n, p))
    target = z @ theta_true + rng.normal(0, 0.1, (k, p))
    theta, cov = np.zeros((n, p)), np.eye(n) * 1e9
    for i in range(k):
        theta, cov, _ = rls_update(theta, cov, z[i], target[i], 1.0)
    batch, *_ = np.linalg.lstsq(z, target, rcond=None)
    assert np.max(np.abs(theta - batch)) < 1e-6


def test_inplace_update_agrees_with_pure_function():
    """IncrementalModel._update (BLAS, Cov = scale * Q in one triangle) and the pure
    rls_update agree to 1e-12 relative over 200 steps."""
    rng = np.random.default_rng(3)
    mdl = IncrementalModel(2, 2, 3, 0.995, 10.0)
    theta, cov = mdl.theta.copy(), mdl.cov.copy()
    for _ in range(200):
        mdl.z[:] = rng.normal(size=mdl.n)
        target = rng.normal(size=2)
        theta, cov, eps = rls_update(theta, cov, mdl.z, target, 0.995, mdl.cov_trace_max)
        eps2 = mdl._update(target)
        np.testing.assert_allclose(eps2, eps, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mdl.theta, theta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mdl.cov, cov, rtol=1e-12, atol=1e-9)


@pytest.mark.slow
def test_no_excitation_for_a_million_steps_keeps_covariance_finite():
    """10^6 updates with a zero regressor at gamma = 0.99995: without the cap Cov would grow by
    e^50; with it trace(Cov) stays at trace(Cov0) = 2e3 exactly (measured 2000.0)."""
    mdl = IncrementalModel(1, 1, 1, 0.99995, 1e3)
    zero = np.zeros(1)
    for _ in range(1_000_000):
        mdl._update(zero)
    assert np.all(np.isfinite(mdl.cov))
    assert np.trace(mdl.cov) <= mdl.cov_trace_max * (1 + 1e-9)
    np.testing.assert_allclose(mdl.cov, mdl.cov.T, atol=0)


def test_constant_input_paper_size_model_stays_bounded():
    """N = 50 (the paper's), constant input and output for 5000 samples through observe/commit:
    the covariance stays symmetric, finite and at most trace(Cov0)."""
    mdl = IncrementalModel(2, 2, 50, 0.99995, 1e3)
    for _ in range(5000):
        mdl.observe(np.ones(2))
        mdl.commit_input(np.ones(2))
    assert np.isfinite(mdl.cov).all()
    assert np.trace(mdl.cov) <= mdl.cov_trace_max * (1 + 1e-9)
    np.testing.assert_allclose(mdl.cov, mdl.cov.T, atol=1e-9)


def test_missing_sample_fills_gap_and_skips_updates():
    """A NaN sample is not fed to RLS; the next valid one (spanning the gap) is not either."""
    mdl = IncrementalModel(1, 1, 2, 1.0, 1e3)
    for y in (0.0, 1.0, 2.0):
        mdl.observe(np.array([y]))
        mdl.commit_input(np.array([y]))
    n = mdl.n_updates
    eps = mdl.observe(np.array([np.nan]))
    assert np.isnan(eps).all() and mdl.n_updates == n
    mdl.commit_input(np.array([2.0]))
    eps = mdl.observe(np.array([4.0]))
    assert np.isnan(eps).all() and mdl.n_updates == n
    mdl.commit_input(np.array([2.0]))
    mdl.observe(np.array([5.0]))
    assert mdl.n_updates == n + 1
    assert np.isfinite(mdl.theta).all()


def _gain_step_targets(rng, n, gain_before, gain_after):
    """Regressors z (n, 1) ~ N(0, 1) and targets g z + 1e-3 noise (n, 1), the gain stepping
    from gain_before to gain_after halfway."""
    z = rng.normal(size=(n, 1))
    g = np.where(np.arange(n)[:, None] < n // 2, gain_before, gain_after)
    return z, g * z + rng.normal(0.0, 1e-3, (n, 1))


@pytest.mark.parametrize("forgetting, tracks", [(0.98, True), (1.0, False)])
def test_forgetting_tracks_a_changed_gain_within_a_few_memory_lengths(forgetting, tracks):
    """A gain stepping 0.2 -> 0.4 after 300 samples. With gamma = 0.98 (memory 1 / (1 - gamma)
    = 50 samples) both forms of RLS (the pure rls_update and IncrementalModel through
    observe / commit_input) are within 1 % of the new gain 5 memories (250 samples) later
    (measured 0.15 %); without forgetting they still average the two (measured 0.29-0.30),
    so forgetting set to 1.0 in either form fails here."""
    rng = np.random.default_rng(8)
    z, target = _gain_step_targets(rng, 550, 0.2, 0.4)
    theta, cov = np.zeros((1, 1)), np.eye(1) * 1e3
    for zi, ti in zip(z, target, strict=True):
        theta, cov, _ = rls_update(theta, cov, zi, ti, forgetting)
    # the class on dy[t+1] = g du[t] (N = 1, F = 0 and held at 0 by a zero dy regressor)
    mdl = IncrementalModel(1, 1, 1, forgetting, 1e3, theta0=np.zeros((2, 1)))
    y, u = 0.0, 0.0
    gains = np.where(np.arange(551) < 276, 0.2, 0.4)
    for t in range(551):
        mdl.observe(np.array([y]))
        du = rng.normal()
        u += du
        mdl.commit_input(np.array([u]))
        y += gains[t] * du + rng.normal(0.0, 1e-3)
    for estimate in (float(theta[0, 0]), float(mdl.G[0, 0])):
        assert (abs(estimate - 0.4) < 0.004) == tracks, estimate


def test_without_excitation_the_covariance_grows_by_one_over_gamma_per_sample():
    """A zero regressor carries no information: eq. (18) leaves Cov - Cov z z^T Cov / (...) =
    Cov and the forgetting divides it by gamma, so 10 such samples scale it by gamma^-10
    exactly (below the trace cap), in the pure function and in the class (whose regressor goes
    to zero when input and output are held)."""
    gamma = 0.99
    rng = np.random.default_rng(9)
    cov = np.eye(3) + 0.1 * np.ones((3, 3))
    theta = rng.normal(size=(3, 2))
    t2, c2 = theta, cov
    for _ in range(10):
        t2, c2, _ = rls_update(t2, c2, np.zeros(3), np.zeros(2), gamma)
    np.testing.assert_allclose(c2, cov * gamma**-10, rtol=1e-12)
    np.testing.assert_array_equal(t2, theta)

    mdl = IncrementalModel(2, 2, 2, gamma, 1.0, cov_trace_cap=1e6)
    for _ in range(30):  # excite, so that Cov is a general matrix well below the cap
        mdl.observe(rng.normal(size=2))
        mdl.commit_input(rng.normal(size=2))
    for _ in range(3):  # held: the increments, then the whole regressor, go to zero
        mdl.observe(np.ones(2))
        mdl.commit_input(np.ones(2))
    before, n = mdl.cov, mdl.n_updates
    for _ in range(10):
        mdl.observe(np.ones(2))
        mdl.commit_input(np.ones(2))
    assert mdl.n_updates == n + 10
    np.testing.assert_allclose(mdl.cov, before * gamma**-10, rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"p": 0, "m": 2, "window": 5, "forgetting": 0.99, "cov0": 1.0}, "p and m"),
        ({"p": 2, "m": 2, "window": 0, "forgetting": 0.99, "cov0": 1.0}, "window N"),
        ({"p": 2, "m": 2, "window": 5, "forgetting": 1.5, "cov0": 1.0}, "forgetting"),
        ({"p": 2, "m": 2, "window": 5, "forgetting": 0.99, "cov0": -1.0}, "cov0"),
    ],
)
def test_bad_configuration_raises(kwargs, match):
    with pytest.raises(ControllerError, match=match):
        IncrementalModel(**kwargs)
