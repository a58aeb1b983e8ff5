"""The warm-up excitation of the receding-horizon IM-NDI: band- and rate-limited noise."""

import math

import numpy as np
import pytest

from controller import ControllerError, HorizonConfig, HorizonImndiController


def warmup_commands(config: HorizonConfig, n: int = 3000) -> np.ndarray:
    """(n, 2) commands, deg, of n warm-up samples under a zero policy: the excitation alone."""
    ctrl = HorizonImndiController(config=config, warmup_policy=lambda y, r, prev: np.zeros(2))
    return np.array([ctrl.step(np.zeros(2), np.zeros(2)) for _ in range(n)])


def test_excitation_steps_stay_within_the_rate_limit_and_keep_their_spread():
    """Defaults (1 deg, 8 Hz, 60 deg/s at 60 Hz): every step <= 1 deg; the spread over 3000
    samples 0.81 / 0.86 deg (std 1 deg, a little less where the rate limit clips; a filter that
    does not move gives < 0.1), the lag-1 correlation 0.61 / 0.65 (the low-pass alone:
    exp(-2 pi 8 / 60) = 0.43, the clip adds to it; white noise gives ~0)."""
    cfg = HorizonConfig(warmup_samples=10**6, seed=4)
    u = warmup_commands(cfg)
    assert np.abs(np.diff(u, axis=0)).max() <= cfg.exploration_rate_deg_s * cfg.dt_s + 1e-12
    assert np.all((0.6 < u.std(axis=0)) & (u.std(axis=0) < 1.1))
    a = math.exp(-2 * math.pi * cfg.exploration_bandwidth_hz * cfg.dt_s)
    for j in range(2):
        r1 = np.corrcoef(u[:-1, j], u[1:, j])[0, 1]
        assert a - 0.05 < r1 < 0.95


def test_unlimited_band_and_rate_give_white_noise_of_the_seed():
    """math.inf band and rate: the excitation is rng.normal(0, std) of the seed (the command,
    u + (e - u) through the command limits, to 1e-15 deg)."""
    cfg = HorizonConfig(warmup_samples=10**6, seed=9, exploration_bandwidth_hz=math.inf,
                        exploration_rate_deg_s=math.inf, exploration_std_deg=0.5)
    u = warmup_commands(cfg, 50)
    rng = np.random.default_rng(9)
    white = np.array([rng.normal(0.0, 0.5, 2) for _ in range(50)])
    np.testing.assert_allclose(u, white, rtol=0, atol=1e-15)


@pytest.mark.medium
def test_smooth_excitation_moves_less_per_sample_than_white_noise():
    """Mean |step| 0.64 deg against 1.14 deg for white noise of the same std (a 2 Hz band:
    0.34 deg)."""
    smooth = warmup_commands(HorizonConfig(warmup_samples=10**6, seed=1), 2000)
    white = warmup_commands(HorizonConfig(warmup_samples=10**6, seed=1,
                                          exploration_bandwidth_hz=math.inf,
                                          exploration_rate_deg_s=math.inf), 2000)
    assert np.abs(np.diff(smooth, axis=0)).mean() < 0.7 * np.abs(np.diff(white, axis=0)).mean()


@pytest.mark.parametrize("field", ["exploration_bandwidth_hz", "exploration_rate_deg_s"])
def test_bad_excitation_limits_raise(field):
    with pytest.raises(ControllerError, match=field):
        HorizonConfig(**{field: 0.0})
