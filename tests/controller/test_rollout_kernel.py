"""The horizon laws' responses with the compiled rollout bookkeeping
(controller.rollout_kernel) against the array form they replace: equal bit for bit."""

import numpy as np
import pytest

from controller import HorizonConfig, HorizonImndiController
from controller.banded_rls import BandedIncrementalModel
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
