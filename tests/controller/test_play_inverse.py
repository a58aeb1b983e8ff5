"""The backlash inverse on the estimated play state (controller.play_inverse)."""

import numpy as np
import pytest

from controller import ControllerError, HorizonImndiController, InputLimits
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


class Integrating(Scripted):
    """An inner law that adds the given increments du[k] (m,) deg to its own command, which a
    wrapper may revise (revise_command), as the horizon law does."""

    def __init__(self, du_seq: np.ndarray) -> None:
        super().__init__(du_seq)
        self.u = np.zeros(self.m)

    def step(self, y, y_ref, ref_preview=None):
        self.u = self.u + super().step(y, y_ref, ref_preview)
        return self.u.copy()

    def revise_command(self, u):
        self.u = np.asarray(u, float).copy()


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
    from an increment of 0.8 deg beyond the threshold, the crossing's 0.4 deg increment (below
    the 0.5 deg threshold) gets none of it (-1.8) and a crossing on a 0.9 deg increment half
    (0.4 / 0.8: 0.7 - 3 - 1.5 = -3.8)."""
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
    np.testing.assert_allclose(out, [0.0, 4.0, 5.0, 5.0, -1.8, -2.0])
    seq_fast = np.array([[0.0], [1.0], [2.0], [1.6], [0.7], [0.5]])
    inv = PlayInverse(Scripted(seq_fast), 6.0, threshold_deg=0.5, overdrive=1.5,
                      overdrive_full_deg=0.8)
    out = [float(inv.step(np.zeros(1), np.zeros(1))[0]) for _ in seq_fast]
    np.testing.assert_allclose(out, [0.0, 4.0, 5.0, 5.0, -3.8, -2.5])
    for bad in ({"overdrive": 0.5}, {"overdrive": 10.0}, {"overdrive_full_deg": -1.0}):
        with pytest.raises(ControllerError, match="overdrive"):
            PlayInverse(inner, 6.0, **bad)


def test_a_held_sample_pulls_the_law_back_towards_the_play_output():
    """Increments 0, +1, +1, -0.4, -0.2 through width 6, threshold 0.5: with retreat_keep 1 the
    retreat adds up to 0.6 and the servo crosses (2 - 0.6 - 3 = -1.6); with 0.5 the held
    sample's command 1.6 is revised to 2 - 0.2 = 1.8, the next retreat is 0.4 and the servo is
    still held (5.0), and the law was told: its command is 1.8."""
    du = np.array([[0.0], [1.0], [1.0], [-0.4], [-0.2]])
    inv = PlayInverse(Integrating(du), 6.0, threshold_deg=0.5)
    out = [float(inv.step(np.zeros(1), np.zeros(1))[0]) for _ in du]
    np.testing.assert_allclose(out, [0.0, 4.0, 5.0, 5.0, -1.6])
    inner = Integrating(du)
    inv = PlayInverse(inner, 6.0, threshold_deg=0.5, retreat_keep=0.5)
    out = [float(inv.step(np.zeros(1), np.zeros(1))[0]) for _ in du]
    np.testing.assert_allclose(out, [0.0, 4.0, 5.0, 5.0, 5.0])
    assert inner.u[0] == pytest.approx(1.8)
    for bad in (-0.1, 1.5):
        with pytest.raises(ControllerError, match="retreat_keep"):
            PlayInverse(inner, 6.0, retreat_keep=bad)
    with pytest.raises(ControllerError, match="revise_command"):
        PlayInverse(Scripted(du), 6.0, retreat_keep=0.5)


def test_noise_on_a_held_law_crosses_the_play_far_less_with_the_pull_back():
    """A law that, pushed to 2 deg, then adds white noise of 0.2 deg per sample (what the
    measurement noise gives a held station's law) for 600 samples: without the pull back its
    command is a random walk and the servo crosses the 6 deg play again and again; keeping half
    the retreat on each held sample bounds the walk (std 0.2 / sqrt(0.75) = 0.23 deg) and the
    crossings fall to under a third (measured: 38 against 11)."""
    rng = np.random.default_rng(3)
    du = np.r_[[0.0, 1.0, 1.0], rng.normal(0.0, 0.2, 600)][:, None]
    crossings = {}
    for keep in (1.0, 0.5):
        inv = PlayInverse(Integrating(du), 6.0, threshold_deg=0.5, retreat_keep=keep)
        sides = []
        for _ in du:
            inv.step(np.zeros(1), np.zeros(1))
            sides.append(float(inv.side[0]))
        crossings[keep] = int(np.count_nonzero(np.diff(sides[3:])))
    assert crossings[0.5] * 3 < crossings[1.0], crossings


def test_a_revised_command_is_what_the_horizon_law_and_its_model_take():
    """HorizonImndiController.revise_command: the law's command and its model's last input and
    newest input increment move to the revised command."""
    law = HorizonImndiController(2, 2)
    for _ in range(3):
        law.step(np.zeros(2), np.zeros(2))
    model = law.model
    du_before, u_before = model.z[model.n_y : model.n_y + 2].copy(), law.u.copy()
    law.revise_command(u_before + np.array([0.3, -0.1]))
    np.testing.assert_allclose(law.u, u_before + [0.3, -0.1])
    np.testing.assert_allclose(model.u_last, law.u)
    np.testing.assert_allclose(model.z[model.n_y : model.n_y + 2], du_before + [0.3, -0.1])


def test_where_the_reference_holds_still_a_push_must_pass_the_dead_band():
    """Commands 0, 1, 2, 2.1, 2.2, 2.4 through width 6, threshold 0.5: everywhere still (still_mm
    inf) with a 0.3 deg dead band, the pushes of 0.1 and 0.2 deg past the play's output (2) are
    held at 5 and the push of 0.4 moves the servo to 5.4 at once; without the dead band the
    servo follows every push (5.1, 5.2)."""
    u = np.array([[0.0], [1.0], [2.0], [2.1], [2.2], [2.4]])
    outs = {}
    for name, kw in (("plain", {}), ("still", {"still_mm": np.inf, "still_deadband_deg": 0.3})):
        inv = PlayInverse(Scripted(u), 6.0, threshold_deg=0.5, **kw)
        outs[name] = [float(inv.step(np.zeros(1), np.zeros(1))[0]) for _ in u]
    np.testing.assert_allclose(outs["plain"], [0.0, 4.0, 5.0, 5.1, 5.2, 5.4])
    np.testing.assert_allclose(outs["still"], [0.0, 4.0, 5.0, 5.0, 5.0, 5.4])


def _run(inv, n, preview, err_mm=0.0):
    return np.array([inv.step(np.full(1, err_mm), np.zeros(1), preview) for _ in range(n)])


def test_the_still_settings_apply_only_where_the_previewed_reference_holds_and_errs_little():
    """A command of 2 deg then noise of 0.3 deg per sample (seeded), still_mm 0.05 with a
    0.4 deg dead band and a 1.5 deg still threshold: with a moving preview (0.5 mm over the
    horizon) or an error of 0.3 mm beyond still_error_mm 0.2, or no preview, the servo
    commands are those of the plain inverse exactly; with a preview that holds and a small
    error the servo crosses the play under half as often (measured: 10 against 30) and moves
    less."""
    rng = np.random.default_rng(5)
    u = np.r_[[0.0, 1.0, 2.0], 2.0 + np.cumsum(rng.normal(0.0, 0.3, 300))][:, None]
    held = np.zeros((9, 1))
    moving = np.linspace(0.0, 0.5, 9)[:, None]
    still = {"still_mm": 0.05, "still_deadband_deg": 0.4, "still_threshold_deg": 1.5,
             "still_error_mm": 0.2}
    plain = _run(PlayInverse(Scripted(u), 6.0), len(u), moving)
    for preview, err in ((moving, 0.0), (held, 0.3), (None, 0.0)):
        np.testing.assert_array_equal(_run(PlayInverse(Scripted(u), 6.0, **still), len(u),
                                           preview, err), plain)
    quiet = _run(PlayInverse(Scripted(u), 6.0, **still), len(u), held)
    crossings = [int(np.count_nonzero(np.abs(np.diff(x[:, 0])) > 3.0)) for x in (plain, quiet)]
    assert crossings[1] * 2 < crossings[0], crossings
    assert np.abs(np.diff(quiet[:, 0])).sum() < np.abs(np.diff(plain[:, 0])).sum()


def test_bad_still_settings_are_refused():
    """Negative still_mm, dead band or still threshold, still_error_mm 0, and a preview whose
    columns are not one per servo: ControllerError naming the setting."""
    inner = Scripted(np.zeros((3, 2)))
    for bad in ({"still_mm": -1.0}, {"still_deadband_deg": -0.1},
                {"still_threshold_deg": -0.5}, {"still_error_mm": 0.0}):
        with pytest.raises(ControllerError, match="still"):
            PlayInverse(inner, 6.0, **bad)
    inv = PlayInverse(inner, 6.0, still_mm=0.05, still_deadband_deg=0.2)
    with pytest.raises(ControllerError, match="one column per servo"):
        inv.step(np.zeros(2), np.zeros(2), np.zeros((9, 3)))
    assert inv.max_step_deg == pytest.approx(InputLimits().du_max_deg + 0.5 + 6.0)


def test_an_error_anywhere_on_the_span_ends_the_still_settings_everywhere():
    """Two servos, both references held, still_error_mm 0.2: with errors (0, 0) both servos
    count as still; with (0, 0.3) (a gust reaching station 1) or a station unmeasured, neither
    does."""
    inv = PlayInverse(Scripted(np.zeros((1, 2))), 6.0, still_mm=0.05, still_deadband_deg=0.2,
                      still_error_mm=0.2)
    held = np.zeros((9, 2))
    np.testing.assert_array_equal(inv.still(np.zeros(2), np.zeros(2), held), [True, True])
    for y in ([0.0, 0.3], [0.0, np.nan]):
        np.testing.assert_array_equal(inv.still(np.array(y), np.zeros(2), held), [False, False])
