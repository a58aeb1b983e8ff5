"""The banded RLS kernel (controller.banded_rls_kernel) against its form on the upper
triangle of Q, compiled the same way: every output equal exactly."""

import numpy as np
import pytest
from numba import njit

from controller.banded_rls_kernel import update_blocks


@njit(cache=False, error_model="numpy")
def upper_triangle_form(q, theta_b, scale, trace_max, rows, n_rows, outputs, z, target,
                        forgetting, theta, eps):
    """The update on the upper triangle of each Q_b (i <= j), row-major sums."""
    n_blocks, n_max = rows.shape
    zb = np.empty(n_max)
    qz = np.empty(n_max)
    dth = np.empty((n_max, 2))
    n_bad = 0
    for b in range(n_blocks):
        n = n_rows[b]
        for i in range(n):
            zb[i] = z[rows[b, i]]
        for i in range(n):
            s = 0.0
            for j in range(i):
                s += q[b, j, i] * zb[j]
            for j in range(i, n):
                s += q[b, i, j] * zb[j]
            qz[i] = s
        c = scale[b]
        zcz = 0.0
        for i in range(n):
            zcz += zb[i] * (c * qz[i])
        denom = forgetting + zcz
        finite = True
        e0 = 0.0
        e1 = 0.0
        for o in range(2):
            s = 0.0
            for i in range(n):
                s += zb[i] * theta_b[b, i, o]
            e = target[outputs[b, o]] - s
            if o == 0:
                e0 = e
            else:
                e1 = e
            g = e / denom
            for i in range(n):
                d = g * (c * qz[i])
                dth[i, o] = d
                if not np.isfinite(d):
                    finite = False
        if not finite:
            n_bad += 1
            eps[outputs[b, 0]] = np.nan
            eps[outputs[b, 1]] = np.nan
            continue
        for i in range(n):
            for o in range(2):
                theta_b[b, i, o] += dth[i, o]
                theta[rows[b, i], outputs[b, o]] = theta_b[b, i, o]
        a = -c / denom
        for i in range(n):
            ai = a * qz[i]
            for j in range(i, n):
                q[b, i, j] += ai * qz[j]
        trace = 0.0
        for i in range(n):
            trace += q[b, i, i]
        if c * trace < trace_max[b]:
            c /= forgetting
        if not 1e-8 < c < 1e8:
            for i in range(n):
                for j in range(i, n):
                    q[b, i, j] *= c
            c = 1.0
        scale[b] = c
        eps[outputs[b, 0]] = e0
        eps[outputs[b, 1]] = e1
    return n_bad


def _blocks(n_blocks=6, window=4, p=12):
    """Banded blocks of a p-output model (rows, n_rows, outputs) as controller.banded_rls
    lays them out (band 1, output band 1), the largest block first padded."""
    n_y = window * p
    rows, sizes = [], []
    for k in range(n_blocks):
        near = np.arange(2 * max(k - 1, 0), 2 * min(k + 2, n_blocks))
        rows.append(np.concatenate([i * p + near for i in range(window)]
                                   + [n_y + i * p + near for i in range(window)]))
        sizes.append(rows[-1].size)
    n_max = max(sizes)
    out = np.zeros((n_blocks, n_max), dtype=np.int64)
    for k, r in enumerate(rows):
        out[k, : r.size] = r
    outputs = np.array([[2 * k, 2 * k + 1] for k in range(n_blocks)], dtype=np.int64)
    return out, np.array(sizes, dtype=np.int64), outputs, 2 * n_y


def _run(kernel, forgetting, cap, n_steps, seed=5):
    """n_steps updates on a random regressor stream from Q = I, theta = 0; the state and
    every step's eps and count of skipped blocks."""
    rng = np.random.default_rng(seed)
    rows, n_rows, outputs, n = _blocks()
    n_blocks, n_max = rows.shape
    q = np.zeros((n_blocks, n_max, n_max))
    for b in range(n_blocks):
        q[b, : n_rows[b], : n_rows[b]] = np.eye(n_rows[b])
    theta_b, theta = np.zeros((n_blocks, n_max, 2)), np.zeros((n, 12))
    scale = np.full(n_blocks, 1e3)
    trace_max = cap * n_rows * 1e3
    trace = []
    for k in range(n_steps):
        z = rng.normal(0.0, 1.0, n) * (1e-3 if k > n_steps // 2 else 1.0)
        target = rng.normal(0.0, 1.0, 12)
        if k % 17 == 5:
            target[rng.integers(12)] = np.inf  # its block's update not finite: skipped
        eps = np.empty(12)
        n_bad = kernel(q, theta_b, scale, trace_max, rows, n_rows, outputs, z, target,
                       forgetting, theta, eps)
        trace.append((eps, n_bad, scale.copy()))
    return q, theta_b, scale, theta, trace, n_rows


@pytest.mark.medium
def test_update_blocks_equals_the_upper_triangle_form_bit_for_bit():
    """60 updates of six banded blocks (sizes 32 and 48, window 4), an infinite target every
    17 samples (its block skipped) and, in the second half, a regressor 1000 x smaller
    (forgetting 0.9: the trace reaches its cap; forgetting 0.5 without a cap: the scale
    passes 1e8 and Q is rescaled): Theta, the blocks' state, eps, the scales and the skip
    counts equal exactly, and each stored Q_b is exactly symmetric with the reference's upper
    triangle."""
    for forgetting, cap in ((0.9, 1.0), (0.5, np.inf)):
        got = _run(update_blocks, forgetting, cap, 60)
        want = _run(upper_triangle_form, forgetting, cap, 60)
        n_rows = got[5]
        for b, n in enumerate(n_rows):
            q_got, q_want = got[0][b, :n, :n], want[0][b, :n, :n]
            np.testing.assert_array_equal(np.triu(q_got), np.triu(q_want))
            np.testing.assert_array_equal(q_got, q_got.T)
        for g, w in zip(got[1:4], want[1:4], strict=True):
            np.testing.assert_array_equal(g, w)
        n_skipped = 0
        n_rescaled = 0
        for (eps_g, bad_g, c_g), (eps_w, bad_w, c_w) in zip(got[4], want[4], strict=True):
            np.testing.assert_array_equal(eps_g, eps_w)
            np.testing.assert_array_equal(c_g, c_w)
            assert bad_g == bad_w
            n_skipped += bad_g
            n_rescaled += int(np.sum(c_g == 1.0))
        assert n_skipped == 4  # samples 5, 22, 39, 56: one block each
        assert (n_rescaled > 0) == (forgetting == 0.5)
