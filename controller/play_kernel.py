"""One sample of the play-state inverse's state update (controller.play_inverse) for every
servo in one compiled call: the same comparisons and arithmetic, element by element, as the
array form it replaces (a whole-wing step has twelve servos, where two dozen numpy calls
cost more than the arithmetic), so results are equal bit for bit.
"""

from __future__ import annotations

from numba import njit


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
