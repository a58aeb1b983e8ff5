"""The compiled play-state update, still test and overdrive (controller.play_kernel) against their
array forms."""

import math

import numpy as np

from controller.play_kernel import overdrive_kick, play_update, still_servos


def array_form(u, b, side, last_out, still, dead_s, thr_s, thr, half, lo, hi, keep):
    """The update as numpy array operations: (b, side, last_out, moved, crossed, revised)."""
    dead = np.where(still, dead_s, 0.0)
    thr = np.where(still, thr_s, thr)
    ahead = side * (u - b)
    on = (side != 0) & np.where(dead > 0, ahead > dead, ahead >= 0)
    up = on & (side > 0) | (side <= 0) & (u > b + thr)
    down = on & (side < 0) | (side >= 0) & (u < b - thr)
    new_side = np.where(up, 1.0, np.where(down, -1.0, side))
    crossed = new_side * side < 0
    moved = up | down
    b = np.where(moved, u, b)
    out = u + half * new_side
    if last_out is not None:
        out = np.where(moved, out, last_out)
    out = np.clip(out, lo, hi)
    revised = np.where(moved, u, b + keep * (u - b))
    return b, new_side, out, moved, crossed, revised


def test_play_update_equals_the_array_form_bit_for_bit():
    """600 samples of 12 servos (random walks with jumps and NaN, the still settings on a
    random subset, commands beyond the limits): every output equal exactly."""
    rng = np.random.default_rng(7)
    m, lo, hi = 12, -30.0, 30.0
    half = rng.uniform(0.0, 4.0, m)
    b, side, last = np.zeros(m), np.zeros(m), None
    u = np.zeros(m)
    n_moved = n_crossed = 0
    for k in range(600):
        u = u + rng.normal(0.0, 1.0, m) + (rng.random(m) < 0.05) * rng.normal(0.0, 10.0, m)
        if k % 97 == 0:
            u[rng.integers(m)] = np.nan
        u = np.where(np.isfinite(u), u, 0.0) if k % 97 == 1 else u
        still = rng.random(m) < 0.5
        want = array_form(u, b, side, last, still, 0.3, 1.5, 0.5, half, lo, hi, 0.5)
        got_b, got_side = b.copy(), side.copy()
        got_last = np.zeros(m) if last is None else last.copy()
        moved, crossed, revised = (np.empty(m, bool), np.empty(m, bool), np.empty(m))
        play_update(u, got_b, got_side, got_last, last is not None, still, 0.3, 1.5, 0.5, half,
                    lo, hi, 0.5, moved, crossed, revised)
        for w, g in zip(want, (got_b, got_side, got_last, moved, crossed, revised), strict=True):
            np.testing.assert_array_equal(g, w)
        b, side, last = want[0], want[1], want[2]
        n_moved += int(moved.sum())
        n_crossed += int(crossed.sum())
    assert n_moved > 300 and n_crossed > 30  # both branches exercised


def still_array_form(preview, y, y_ref, still_mm, still_error_mm):
    """PlayInverse.still's array form for a preview given."""
    m = preview.shape[1]
    still = np.ones(m, dtype=bool)
    if math.isfinite(still_mm):
        still = preview.max(axis=0) - preview.min(axis=0) < still_mm
    if math.isfinite(still_error_mm):
        if not np.all(np.abs(y[:m] - y_ref[:m]) < still_error_mm):
            return np.zeros(m, dtype=bool)
    return still


def test_still_servos_equals_the_array_form():
    """300 random previews (9 x 12, some columns flat, a NaN now and then) and errors about
    the error threshold, with the still and error tests on or off (math.inf): the same
    servos still, with both verdicts present."""
    rng = np.random.default_rng(9)
    n_still = n_servos = 0
    for i in range(300):
        preview = rng.normal(0.0, 1.0, 12) + rng.choice([0.0, 0.01], (9, 12))
        if i % 11 == 0:
            preview[rng.integers(9), rng.integers(12)] = np.nan
        y = rng.normal(0.0, 1.0, 14)
        y_ref = y[:12] + rng.normal(0.0, 0.05, 12)
        still_mm = (0.05, math.inf)[i % 5 == 0]
        error_mm = (0.15, math.inf)[i % 3 == 0]
        got = np.empty(12, dtype=bool)
        still_servos(preview, y[:12], y_ref, still_mm, error_mm, got)
        np.testing.assert_array_equal(got, still_array_form(preview, y, y_ref, still_mm,
                                                            error_mm))
        n_still += int(got.sum())
        n_servos += 12
    assert 0 < n_still < n_servos


def test_overdrive_kick_equals_the_array_form_bit_for_bit():
    """400 random samples of 12 servos (increments about the threshold, a third crossed,
    commands near the limits), overdrive full at 1 deg and at 0 (always all): the command
    equals the array form's in every bit, and kicks are clipped at both limits."""
    rng = np.random.default_rng(13)
    lo, hi = -30.0, 30.0
    n_clipped = 0
    for i in range(400):
        last = rng.uniform(-31.0, 31.0, 12)
        du = rng.normal(0.0, 1.0, 12)
        half, side = rng.uniform(0.0, 4.0, 12), rng.choice([-1.0, 0.0, 1.0], 12)
        crossed = rng.random(12) < 0.3
        full = (1.0, 0.0)[i % 4 == 0]
        share = (np.ones_like(du) if full == 0 else np.clip(
            (np.abs(du) - 0.5) / full, 0.0, 1.0))
        kick = (2.0 - 1.0) * 2.0 * half * side * crossed * share
        want = np.clip(last + kick, lo, hi)
        got = np.empty(12)
        overdrive_kick(last, du, half, side, crossed, 2.0, 0.5, full, lo, hi, got)
        np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))
        n_clipped += int(np.sum((got == lo) | (got == hi)))
    assert n_clipped > 100
