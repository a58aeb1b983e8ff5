"""The backlash inverse on the estimated play state (controller.play_inverse)."""

import numpy as np
import pytest

from controller import ControllerError, InputLimits
from controller.play_inverse import PlayInverse


class Scripted:
    """An inner controller that commands a given sequence u[k] (m,) deg."""

    def __init__(self, u_seq: np.ndarray, limits: InputLimits | None = None) -> None:
        self.u_seq, self.k, self.m = np.asarray(u_seq, float), 0, np.asarray(u_seq).shape[1]
        self.limits = limits or InputLimits()
        self.held = False

    def step(self, y, y_ref, ref_preview=None):
        u = self.u_seq[self.k]
        self.k += 1
        return u.copy()


def play(a: float, b: float, half: float) -> float:
    """The play operator: output b moved only when the input a pushes it, deg."""
    return min(max(b, a - half), a + half)


def test_through_a_play_of_the_same_width_the_output_follows_the_command():
    """A sine (10 deg, 0.5 Hz at 60 Hz) plus 0.1 deg noise through the inverse and a 6 deg play
    of the same width: the play's output stays within the threshold (0.5 deg) of the command
    (without the inverse it lags by the half play, 3 deg); noise reversals below the threshold
    do not move the servo (its command reverses only at the sine's 8 extremes in 8 s)."""
    rng = np.random.default_rng(1)
    t = np.arange(480) / 60.0
    u = 10.0 * np.sin(np.pi * t) + rng.normal(0.0, 0.1, t.size)
    inv = PlayInverse(Scripted(u[:, None]), 6.0, threshold_deg=0.5)
    b, b_raw, out, err, err_raw = 0.0, 0.0, [], [], []
    for uk in u:
        s = float(inv.step(np.zeros(1), np.zeros(1))[0])
        b, b_raw = play(s, b, 3.0), play(uk, b_raw, 3.0)
        out.append(s)
        err.append(b - uk)
        err_raw.append(b_raw - uk)
    steady = slice(60, None)
    assert np.max(np.abs(err[steady])) <= 0.5 + 1e-9
    assert np.max(np.abs(err_raw[steady])) > 2.5
    ds = np.diff(out)
    ds = ds[ds != 0]
    assert np.count_nonzero(np.diff(np.sign(ds))) == 8


def test_a_small_reversal_holds_and_a_large_one_crosses_the_play():
    """Width 6 deg, threshold 0.5: up to 2 deg (servo 2 + 3), back 0.4 deg (held at 5), back
    another 0.4 (0.8 in all: crossed, servo 1.2 - 3), on down (servo 1 - 3)."""
    seq = np.array([[0.0], [1.0], [2.0], [1.6], [1.2], [1.0]])
    inv = PlayInverse(Scripted(seq), 6.0, threshold_deg=0.5)
    out = [float(inv.step(np.zeros(1), np.zeros(1))[0]) for _ in seq]
    np.testing.assert_allclose(out, [0.0, 4.0, 5.0, 5.0, -1.8, -2.0])
    assert inv.max_step_deg == pytest.approx(400.0 / 60.0 + 0.5 + 6.0)


def test_the_servo_command_stays_in_range_and_a_held_law_holds_it():
    inner = Scripted(np.array([[0.0], [28.0], [29.0], [29.0]]))
    inv = PlayInverse(inner, 6.0)
    out = [float(inv.step(np.zeros(1), np.zeros(1))[0]) for _ in range(2)]
    assert out[-1] == 30.0
    inner.held = True
    assert float(inv.step(np.zeros(1), np.zeros(1))[0]) == 30.0
    with pytest.raises(ControllerError, match="width and threshold"):
        PlayInverse(inner, -1.0)


def test_the_overdrive_overshoots_the_crossing_for_one_sample_only():
    """The sequence above with overdrive 1.5: the crossing sample overshoots the 6 deg jump by
    0.5 x 6 = 3 deg (servo -4.8 instead of -1.8), the next sample is the inverse's plain
    command (-2.0); the first push (no side yet, no crossing) is not overdriven; a held sample
    right after a crossing holds the command without the overshoot; with the full overdrive
    from an increment of 0.8 deg, the crossing's 0.4 deg increment gets half of it (-3.3)."""
    seq = np.array([[0.0], [1.0], [2.0], [1.6], [1.2], [1.0]])
    inv = PlayInverse(Scripted(seq), 6.0, threshold_deg=0.5, overdrive=1.5)
    out = [float(inv.step(np.zeros(1), np.zeros(1))[0]) for _ in seq]
    np.testing.assert_allclose(out, [0.0, 4.0, 5.0, 5.0, -4.8, -2.0])
    assert inv.max_step_deg == pytest.approx(400.0 / 60.0 + 0.5 + 9.0)
    inner = Scripted(seq)
    inv = PlayInverse(inner, 6.0, threshold_deg=0.5, overdrive=1.5)
    out = [float(inv.step(np.zeros(1), np.zeros(1))[0]) for _ in range(5)]
    inner.held = True
    assert out[-1] == pytest.approx(-4.8)
    assert float(inv.step(np.zeros(1), np.zeros(1))[0]) == pytest.approx(-1.8)
    inv = PlayInverse(Scripted(seq), 6.0, threshold_deg=0.5, overdrive=1.5,
                      overdrive_full_deg=0.8)
    out = [float(inv.step(np.zeros(1), np.zeros(1))[0]) for _ in seq]
    np.testing.assert_allclose(out, [0.0, 4.0, 5.0, 5.0, -3.3, -2.0])
    for bad in ({"overdrive": 0.5}, {"overdrive": 10.0}, {"overdrive_full_deg": -1.0}):
        with pytest.raises(ControllerError, match="overdrive"):
            PlayInverse(inner, 6.0, **bad)
