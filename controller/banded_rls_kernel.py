"""One RLS step (Sun et al. 2022, eqs. 15-18) of every module block of the banded model in
one compiled call (controller.banded_rls).

The blocks' state is padded to the largest block: Q (B, n_max, n_max), Cov_b = scale[b] Q_b,
each Q_b stored whole and exactly symmetric (the entry below the diagonal is computed with
the same operations as its mirror above it); theta_b (B, n_max, 2); block b reads z at
rows[b, :n_rows[b]] and predicts outputs[b] (2,). The same algebra as
controller.rls.rls_update_inplace (BLAS there, loops here: a whole-wing step makes six small
updates, where the calls cost more than the arithmetic), so results agree to rounding. The
loops run along the rows of Q (contiguous) with every sum taken in the order of its terms'
index, so that they vectorise across a row without reordering any sum.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def update_blocks(q, theta_b, scale, trace_max, rows, n_rows, outputs, z, target, forgetting,
                  theta, eps):
    """Update every block in place (q, theta_b, scale) and write its entries of the whole
    model's theta (n, p) and its outputs' prediction errors into eps (p,). A block whose
    update would make its Theta non-finite is left as it was and its eps set NaN.
    Returns the number of such blocks."""
    n_blocks, n_max = rows.shape
    zb = np.empty(n_max)
    qz = np.empty(n_max)
    aqz = np.empty(n_max)
    dth = np.empty((n_max, 2))
    n_bad = 0
    for b in range(n_blocks):
        n = n_rows[b]
        qb = q[b]
        for i in range(n):
            zb[i] = z[rows[b, i]]
            qz[i] = 0.0
        for j in range(n):  # Q z: qz[i] = sum over j = 0 .. n-1 of Q[j, i] z[j], in j order
            zj = zb[j]
            row = qb[j]
            for i in range(n):
                qz[i] += row[i] * zj
        c = scale[b]
        zcz = 0.0
        for i in range(n):
            zcz += zb[i] * (c * qz[i])
        denom = forgetting + zcz  # gamma + z^T Cov z
        finite = True
        e0 = 0.0
        e1 = 0.0
        for o in range(2):  # eq. (16), and eq. (17)'s increment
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
        a = -c / denom  # eq. (18): Cov - Cov z z^T Cov / denom = c (Q - (c / denom) Qz Qz^T)
        for i in range(n):
            aqz[i] = a * qz[i]
        for r in range(n):  # entry (i, j), i <= j, and its mirror: += (a qz[i]) qz[j]
            row = qb[r]
            qr = qz[r]
            for i in range(r):
                row[i] += aqz[i] * qr
            ar = aqz[r]
            for j in range(r, n):
                row[j] += ar * qz[j]
        trace = 0.0
        for i in range(n):
            trace += qb[i, i]
        if c * trace < trace_max[b]:
            c /= forgetting  # eq. (18), forgetting; skipped at the cap (anti-windup)
        if not 1e-8 < c < 1e8:  # keep Q well scaled
            for i in range(n):
                row = qb[i]
                for j in range(n):
                    row[j] *= c
            c = 1.0
        scale[b] = c
        eps[outputs[b, 0]] = e0
        eps[outputs[b, 1]] = e1
    return n_bad
