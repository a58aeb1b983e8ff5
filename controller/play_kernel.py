"""One sample of the play-state inverse's state update (controller.play_inverse) for every
servo in one compiled call, and its test of which servos hold still: the same comparisons and
arithmetic, element by element, as the array forms they replace (a whole-wing step has
twelve servos, where two dozen numpy calls cost more than the arithmetic), so results are
equal bit for bit.
"""

from __future__ import annotations

import math

from numba import njit

from controller.horizon_kernel import column_span


@njit(cache=True)
def play_update(u, b, side, last_out, has_last, still, still_deadband, still_threshold,
                threshold, half, lo, hi, keep, moved, crossed, revised):
    """Update b (estimated play output, deg), side (+1 / -1 / 0: the side in contact) and
    last_out (the servo command, clipped to [lo, hi] deg) in place from the law's command u
    (m,) deg; still (m,) bool: the servos under the still settings. Writes moved (the play
    output follows u), crossed (the side flipped) and revised (u, or for a held servo its
    retreat from b kept by `keep`). has_last: last_out holds the last sample's command."""
    for j in range(u.shape[0]):
        s = side[j]
        dead = still_deadband if still[j] else 0.0
        thr = still_threshold if still[j] else threshold
        ahead = s * (u[j] - b[j])  # how far u pushes on the side in contact
        on = s != 0 and (ahead > dead if dead > 0 else ahead >= 0)
        up = (on and s > 0) or (s <= 0 and u[j] > b[j] + thr)
        down = (on and s < 0) or (s >= 0 and u[j] < b[j] - thr)
        new_s = 1.0 if up else (-1.0 if down else s)
        crossed[j] = new_s * s < 0
        side[j] = new_s
        moved[j] = up or down
        if moved[j]:
            b[j] = u[j]
        out = u[j] + half[j] * new_s
        if has_last and not moved[j]:
            out = last_out[j]
        if out < lo:
            out = lo
        elif out > hi:
            out = hi
        last_out[j] = out
        revised[j] = u[j] if moved[j] else b[j] + keep * (u[j] - b[j])


@njit(cache=True)
def still_servos(preview, y, y_ref, still_mm, still_error_mm, out):
    """out (m,) bool: servo j still while column j of preview (rows >= 1, m) spans less than
    still_mm (math.inf: every servo; a NaN: not still), all False unless every error
    |y_i - y_ref_i| (i below the sizes of y and y_ref, mm) is below still_error_mm
    (math.inf: no such test)."""
    m = out.shape[0]
    if math.isfinite(still_error_mm):
        for i in range(min(y.shape[0], y_ref.shape[0])):
            if not abs(y[i] - y_ref[i]) < still_error_mm:
                out[:] = False
                return
    for j in range(m):
        if not math.isfinite(still_mm):
            out[j] = True
            continue
        out[j] = column_span(preview, j, 1, preview[0, j]) < still_mm


@njit(cache=True)
def _clip(x, lo, hi):
    """numpy's clip of one float: NaN kept, a tie gives the bound."""
    if x != x:
        return x
    x = x if x > lo else lo
    return x if x < hi else hi


@njit(cache=True)
def overdrive_kick(last_out, du, half, side, crossed, overdrive, threshold, full, lo, hi,
                   out):
    """out (m,) deg: the servo command last_out with the crossings' overdrive,
    last_out + (overdrive - 1) 2 half side crossed share clipped to [lo, hi], share the
    law's increment du past the threshold over full, clipped to [0, 1] (full 0: 1)."""
    g2 = (overdrive - 1.0) * 2.0
    for j in range(out.shape[0]):
        share = 1.0 if full == 0 else _clip((abs(du[j]) - threshold) / full, 0.0, 1.0)
        kick = g2 * half[j] * side[j] * (1.0 if crossed[j] else 0.0) * share
        out[j] = _clip(last_out[j] + kick, lo, hi)
