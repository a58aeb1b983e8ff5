"""The horizon laws' compiled per-step work (controller.horizon_kernel) and the multivariable
law's solve against the forms they replace: equal bit for bit."""

import numpy as np
import pytest
from scipy.linalg.lapack import dpotrf, dpotrs

from controller import HorizonConfig, HorizonImndiController
from controller.banded_rls import BandedIncrementalModel
from controller.horizon_kernel import moving_penalty, regularise
from controller.multivariable import MultivariableImndiController


def array_form(law, y):
    """y_free (H, p) and S (H p, H m) as numpy array operations on the law's buffer."""
    model, h, p, pt, m = law.model, law.config.horizon, law.model.p, law.p, law.m
    n_win, q = model.window, model.p + m
    buf = law._rollout.copy()
    blocks = buf.reshape(buf.shape[0], h + n_win, q)
    blocks[:, h:, :p] = model.z[: model.n_y].reshape(n_win, p)
    blocks[:, h + 1 :, p:] = model.z[model.n_y : model.n - m].reshape(n_win - 1, m)
    theta_b = model.theta[law._block_rows]
    for k in range(h):
        lo = (h - k) * q
        buf[:, lo - q : lo - q + p] = buf[:, lo : lo + model.n] @ theta_b
    acc = np.empty((buf.shape[0], h + 1, p))
    acc[:, 0] = y
    acc[:, 1:] = blocks[:, h - 1 :: -1, :p]
    np.cumsum(acc, axis=1, out=acc)
    ypred = acc[:, 1:, :pt]
    y_free = ypred[0].copy()
    forced = ypred[1:] - y_free
    if law.impulses_at_every_step:
        return y_free, forced.reshape(h * m, h * pt).T
    ik = np.arange(h)[:, None] - np.arange(h)[None, :]
    markov = np.zeros((h + 1, pt, m))
    markov[:h] = forced.transpose(1, 2, 0)
    return y_free, markov[np.where(ik >= 0, ik, h)].transpose(0, 2, 1, 3).reshape(h * pt, h * m)


def _laws():
    cfg = HorizonConfig()
    banded = BandedIncrementalModel(6, 1, cfg.window, cfg.forgetting, cfg.cov0,
                                    output_band=1)
    return {
        "single module with 2 neighbours": HorizonImndiController(2, 2, cfg, extra_outputs=2),
        "multivariable": MultivariableImndiController(6, 1, cfg),
        "full 12 x 12 on the banded model": HorizonImndiController(12, 12, cfg, model=banded),
    }


@pytest.mark.parametrize("name", list(_laws()))
def test_responses_equal_the_array_form_bit_for_bit(name):
    """20 random models (Theta of std 0.3, a regressor of std 0.1 mm / deg) per law: the free
    response and S equal the array form's exactly; S carries the forced responses (nonzero)."""
    law = _laws()[name]
    rng = np.random.default_rng(11)
    model = law.model
    for _ in range(20):
        model.theta[:] = rng.normal(0.0, 0.3, model.theta.shape)
        model.z[:] = rng.normal(0.0, 0.1, model.n)
        y = rng.normal(0.0, 2.0, model.p)
        want_free, want_s = array_form(law, y)
        got_free, got_s = law.predict_responses(y)
        np.testing.assert_array_equal(got_free, want_free)
        np.testing.assert_array_equal(got_s, want_s)
        assert np.count_nonzero(got_s) > got_s.size // 3


def test_moving_penalty_equals_the_array_form_bit_for_bit():
    """200 random previews of 12 stations (steps of 0 or a few 0.01 mm about the moving
    threshold, a NaN now and then): the penalty vector equals the array form's exactly, with
    both values present."""
    rng = np.random.default_rng(4)
    n_moving = 0
    for i in range(200):
        now = rng.normal(0.0, 1.0, 12)
        target = now + np.cumsum(rng.choice([0.0, 0.01, -0.02], (8, 12)), axis=0)
        if i % 7 == 0:
            target[rng.integers(8), rng.integers(12)] = np.nan
        span = np.maximum(target.max(axis=0), now) - np.minimum(target.min(axis=0), now)
        row = np.where(span >= 0.05, 0.08, 0.06)
        want = np.broadcast_to(row, (8, 12)).ravel()
        got = np.empty(96)
        moving_penalty(target, now, 0.05, 0.08, 0.06, got)
        np.testing.assert_array_equal(got, want)
        n_moving += int((got == 0.08).sum())
    assert 0 < n_moving < 200 * 96


def test_regularise_equals_the_array_form():
    """The diagonal added in place equals a.flat[:: n + 1] += penalty exactly, and the
    finiteness verdict that of np.isfinite(a).all() and np.isfinite(rhs).all(), for a finite
    system and one with an inf in a, a NaN in rhs, an overflow on the diagonal."""
    rng = np.random.default_rng(5)
    base = rng.normal(0.0, 1.0, (96, 96))
    for bad in (None, "a", "rhs", "diagonal"):
        a, rhs, penalty = base.copy(), rng.normal(0.0, 1.0, 96), rng.uniform(0.0, 0.1, 96)
        if bad == "a":
            a[3, 70] = np.inf
        elif bad == "rhs":
            rhs[50] = np.nan
        elif bad == "diagonal":
            a[10, 10], penalty[10] = 1.7e308, 1.7e308
        want = a.copy()
        with np.errstate(over="ignore"):
            want.flat[:: 97] += penalty
        finite = bool(np.isfinite(want).all() and np.isfinite(rhs).all())
        assert regularise(a, penalty, rhs) == finite
        assert finite == (bad is None)
        np.testing.assert_array_equal(a, want)


def test_multivariable_solve_equals_the_wrapped_cholesky_bit_for_bit():
    """The multivariable law's plan (S^T S regularised, LAPACK's Cholesky handed the
    transposed, Fortran-ordered view) equals the plan by the C-ordered call and its
    np.isfinite checks in every bit, on 20 random forced-response matrices (the full 96 x 96
    and a held module's 80 x 80), scalar and per-increment penalties; S^T S exactly
    symmetric."""
    rng = np.random.default_rng(8)
    for i in range(20):
        n = (96, 80)[i % 2]
        s = np.tril(rng.normal(0.0, 0.3, (n, n)))
        err = rng.normal(0.0, 1.0, n)
        penalty = 0.06 if i % 3 else rng.uniform(0.06, 0.08, n)
        a = s.T @ s
        np.testing.assert_array_equal(a, a.T)
        a.flat[:: n + 1] += penalty
        assert np.isfinite(a).all() and np.isfinite(s.T @ err).all()
        c, info = dpotrf(a, lower=0, clean=0, overwrite_a=1)
        want, info2 = dpotrs(c, s.T @ err, lower=0)
        assert info == info2 == 0
        got = MultivariableImndiController._solve(s, err, penalty)
        np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))


def test_a_rollout_leaves_nothing_the_next_one_reads():
    """Two multivariable laws on the same coupled linear plant, 300 samples (warm-up then
    closed loop); before each of its samples the second also rolls out a random state (as
    when the kernels are loaded at construction) and then has garbage written over its
    rollout buffer's outputs and past regressors and its reordered Theta: the commands are
    equal in every bit."""
    cfg = HorizonConfig(warmup_samples=120, seed=2)
    laws = [MultivariableImndiController(6, 1, cfg, warmup_policy=lambda y, r, prev: 4.0 * r)
            for _ in range(2)]
    rng = np.random.default_rng(6)
    gain = 0.08 * (np.eye(12) + 0.3 * np.eye(12, k=1) + 0.3 * np.eye(12, k=-1))
    ys, us = [np.zeros(12), np.zeros(12)], [np.zeros(12), np.zeros(12)]
    for k in range(300):
        t = np.arange(9)[:, None] + k
        preview = 2.0 * np.sin(0.05 * t + 0.4 * np.arange(12))
        noise = rng.normal(0.0, 0.02, 12)
        b = laws[1]
        b.predict_responses(rng.normal(0.0, 3.0, 12))
        h = cfg.horizon
        b._blocks[:, :, :12] = rng.normal(0.0, 9.0, b._blocks[:, :, :12].shape)
        b._blocks[:, h + 1 :, 12:] = rng.normal(0.0, 9.0, b._blocks[:, h + 1 :, 12:].shape)
        b._theta_b[:] = rng.normal(0.0, 9.0, b._theta_b.shape)
        for i, law in enumerate(laws):
            ys[i] = 0.6 * ys[i] + gain @ us[i]
            us[i] = law.step(ys[i] + noise, preview[0], preview)
        np.testing.assert_array_equal(us[1].view(np.int64), us[0].view(np.int64))
    assert laws[0].closed and np.ptp(us[0]) > 1.0
