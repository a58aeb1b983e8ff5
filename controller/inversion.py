"""The safeguarded inversion of the control effectiveness G11 (Sun et al. 2022, Remark 2).

``bound_effectiveness`` puts a sign-preserving lower bound on |G11| entries; ``safe_inverse_solve``
solves G du = v with the singular values of G floored, so that a singular or vanishing G11 cannot
give an unbounded increment; ``bounded_inverse_2x2`` is both for p = m = 2 on Python floats
(the same IEEE operations, bit for bit). Units: G in mm/deg, v in mm, du in deg.
"""

from __future__ import annotations

import math

import numpy as np


def bound_effectiveness(g11: np.ndarray, g_min: np.ndarray) -> np.ndarray:
    """Sign-preserving lower bound on |G11| entries (Remark 2): |g_ij| >= g_min_ij.

    g11 (p, m) mm/deg, g_min (p, m) >= 0 (0 = no bound). A zero entry takes the sign +1.
    """
    sign = np.where(g11 < 0.0, -1.0, 1.0)
    return np.where(np.abs(g11) < g_min, sign * g_min, g11)


def safe_inverse_solve(g: np.ndarray, v: np.ndarray, sigma_min: float) -> np.ndarray:
    """du = G^+ v with the singular values of G (p, m) floored at sigma_min > 0.

    Bounds |du| <= |v| / sigma_min whatever G is (a singular or zero G11 cannot produce an
    unbounded command). For a well-conditioned G this is the plain inverse.
    """
    if g.shape == (2, 2):  # closed-form singular values of a 2x2: fast path when safe
        a, b, c, d = g[0, 0], g[0, 1], g[1, 0], g[1, 1]
        det = a * d - b * c
        fro2 = a * a + b * b + c * c + d * d
        s_min2 = 0.5 * (fro2 - np.sqrt(max(fro2 * fro2 - 4.0 * det * det, 0.0)))
        if s_min2 >= sigma_min * sigma_min and det != 0.0:
            return np.array([d * v[0] - b * v[1], a * v[1] - c * v[0]]) / det
    u_, s, vt = np.linalg.svd(g, full_matrices=False)
    s = np.maximum(s, sigma_min)
    return vt.T @ ((u_.T @ v) / s)


def bounded_inverse_2x2(g11: list, v0: float, v1: float, g_min: float) -> tuple | None:
    """du (du0, du1) = G11b^-1 v: bound_effectiveness (g_min on the diagonal only) then the
    closed-form branch of safe_inverse_solve, on Python floats (same IEEE operations, bit for
    bit); None when the bounded G11 (2, 2) is too close to singular (take the SVD path)."""
    (a, b), (c, d) = g11
    if abs(a) < g_min:
        a = -g_min if a < 0.0 else g_min
    if abs(d) < g_min:
        d = -g_min if d < 0.0 else g_min
    det = a * d - b * c
    fro2 = a * a + b * b + c * c + d * d
    s_min2 = 0.5 * (fro2 - math.sqrt(max(fro2 * fro2 - 4.0 * det * det, 0.0)))
    if s_min2 >= g_min * g_min and det != 0.0:
        return (d * v0 - b * v1) / det, (a * v1 - c * v0) / det
    return None
