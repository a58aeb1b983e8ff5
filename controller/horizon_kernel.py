"""The horizon laws' per-step array work (controller.horizon, controller.multivariable) in
compiled loops: loading the regressors and Theta into the rollout's buffer, the running sums
that turn the predicted increments into outputs, the multivariable law's block Toeplitz
forced-response matrix, the moving-reference penalty and the regularisation of the normal
equations. Each writes the values its array form wrote (copies, comparisons, and sums in
the same order), so results are equal bit for bit; the matrix products and the Cholesky
solve stay with BLAS / LAPACK.

Shapes: blocks (n_scenarios, H + N, q) the rollout buffer by time block, q = p + m; scenario 0
the free response, the others one impulse each.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def load_rollout(blocks, theta_b, z, theta, block_rows, h, p, m):
    """Put the model's regressor z (N (p + m),) = [dy[t] .. dy[t-N+1]; du[t] .. du[t-N+1]]
    into every scenario's past blocks (block h + i: dy[t-i], and du[t-i] for i >= 1; du[t]
    is the scenarios' own), and Theta's rows (N (p + m), p) in the blocks' order
    (block_rows) into theta_b."""
    n_scen, n_blk, _ = blocks.shape
    n_win = n_blk - h
    n_y = n_win * p
    for s in range(n_scen):
        for i in range(n_win):
            for c in range(p):
                blocks[s, h + i, c] = z[i * p + c]
        for i in range(n_win - 1):
            for c in range(m):
                blocks[s, h + 1 + i, p + c] = z[n_y + i * m + c]
    for r in range(block_rows.size):
        for c in range(theta.shape[1]):
            theta_b[r, c] = theta[block_rows[r], c]


@njit(cache=True)
def responses(blocks, y, h, pt, y_free, forced):
    """From the rolled-out increments (block h - 1 - k holds dy_hat[t+k+1]) and y (>= pt,),
    mm: y_free (H, pt), the free response y + the running sum of scenario 0's increments, and
    forced (n_scenarios - 1, H, pt), each impulse scenario's running sum minus y_free."""
    for c in range(pt):
        run = y[c]
        for k in range(h):
            run = run + blocks[0, h - 1 - k, c]
            y_free[k, c] = run
    for s in range(1, blocks.shape[0]):
        for c in range(pt):
            run = y[c]
            for k in range(h):
                run = run + blocks[s, h - 1 - k, c]
                forced[s - 1, k, c] = run - y_free[k, c]


@njit(cache=True)
def toeplitz_forced(forced, s):
    """S (H p, H m) from the responses forced by du[t]_j, forced (m, H, p): block (i, k) is
    the response at step i - k (zero for i < k)."""
    m, h, p = forced.shape
    markov = np.empty((h, p, m))  # the impulse responses by step: markov[d] (p, m)
    for j in range(m):
        for d in range(h):
            for c in range(p):
                markov[d, c, j] = forced[j, d, c]
    for i in range(h):
        for c in range(p):
            row = s[i * p + c]
            for k in range(h):
                if i >= k:
                    src = markov[i - k, c]
                    for j in range(m):
                        row[k * m + j] = src[j]
                else:
                    for j in range(m):
                        row[k * m + j] = 0.0


@njit(cache=True)
def column_span(a, j, start, first):
    """max - min of ``first`` and a[start:, j] (a (n, m)); NaN if any of them is NaN."""
    hi = lo = first
    nan = hi != hi
    for k in range(start, a.shape[0]):
        v = a[k, j]
        if v != v:
            nan = True
        elif v > hi:
            hi = v
        elif v < lo:
            lo = v
    return math.nan if nan else hi - lo


@njit(cache=True)
def moving_penalty(target, now, moving_mm, moving, still, out):
    """out (H m,) in the plan's order: ``moving`` on the servos j whose station's reference
    spans moving_mm or more over [now[j]; target[:, j]] (target (H, m), now (m,) mm; NaN:
    not moving), ``still`` on the others."""
    h, m = target.shape
    for j in range(m):
        w = moving if column_span(target, j, 0, now[j]) >= moving_mm else still
        for k in range(h):
            out[k * m + j] = w


@njit(cache=True)
def regularise(a, penalty, rhs):
    """a (n, n) += diag(penalty) in place (penalty (n,)); True if a and rhs (n,) are then all
    finite."""
    n = a.shape[0]
    for i in range(n):
        a[i, i] += penalty[i]
    zero = rhs - rhs  # x - x: 0 for a finite x, NaN otherwise (no branch: vectorised)
    for i in range(n):
        row = a[i]
        for j in range(n):
            zero[j] += row[j] - row[j]
    for j in range(n):
        if zero[j] != 0.0:
            return False
    return True
