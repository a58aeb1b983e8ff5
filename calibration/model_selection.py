"""Per-camera model selection: free only the intrinsics the data pins.

Every camera starts from f + k1 (or what the user forces). The candidates are the
principal point (cx, cy), radial k2 and tangential (p1, p2), tested per camera at
the solved state by a score (Lagrange-multiplier) test, the likelihood-ratio
test's first-order twin that needs no refit: with S the reduced camera system
(points eliminated) over the free parameters plus the candidate and g its
gradient,

    chi^2 = (g_{F+G}^T S_{F+G}^-1 g_{F+G} - g_F^T S_F^-1 g_F) / sigma^2

is the predicted drop of chi^2 when group G is freed (Gauss-Newton), against
chi^2 with |G| degrees of freedom under the hypothesis that G is where it is
held; sigma is the centroid noise per axis (the noise floor of
calibration.residuals, or the detector's figure), so a model that misses
something is judged against the noise, not against its own inflated residuals.

A group is freed when
- the test rejects at ALPHA (p < 1e-4, scipy.stats.chi2; about the BIC penalty
  ln(n) per parameter at 10^4 sightings per camera), and
- its estimate would mean something: the standard deviation of its effect at the
  camera's farthest sighting, from (S_{F+G}^-1) sigma^2, is at most the limit,
  max(MIN_LIMIT_PX, LIMIT_OF_DIAGONAL x image diagonal) (0.8 px at 1280 x 1024,
  1.4 px at 2048 x 2048: a fraction of a real lens's offset of ~0.5 % of the
  image). Effect of a principal point: its std [px]; of k2: f r^5 std(k2); of
  p1, p2: 3 f r^2 std(p); r the farthest normalised radius. On a narrow field of
  view the principal point trades against the rotation (its std grows as f^2:
  ~0.07 px on a 60 deg ring, ~1-2 px at 12 deg) and k2 against k1, and they
  stay fixed.
One group per camera per round, then a re-solve; the rounds stop when nothing
more is freed. The groups are confounded (p1, p2 mimic part of a principal-point
offset, and on a field of view covered unevenly part of k2), so the most
significant group is not always the one missing: on the default rig's demo a
greedy choice freed p1, p2 first on two cameras whose truth has none. Within a
round the first passing group in the order of a lens model's hierarchy is freed
(principal point, then radial k2, then the decentering p1, p2), and the next is
tested with it free. p1, p2 are tested only with the principal point free: on a
narrow field of view they mimic the offset of a principal point the data cannot
pin (their own std looks small) and would stand in for it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from calibration.bundle import Linearisation, Observations, schur
from calibration.model import INDEX, N_CAMERA_PARAMETERS, RigState

CANDIDATES = (("cx", "cy"), ("k2",), ("p1", "p2"))
ALPHA = 1e-4
MIN_LIMIT_PX = 0.5
LIMIT_OF_DIAGONAL = 5e-4
MAX_ROUNDS = 4
P = N_CAMERA_PARAMETERS


@dataclass(frozen=True)
class Decision:
    """The test of one candidate group of one camera.

    chi2, dof, p_value: the score test; std_px: the std of the group's effect at the
    farthest sighting if freed; limit_px: the largest std that means something;
    freed: the group is in the final model; forced: the user decided (--model).
    """

    names: tuple[str, ...]
    chi2: float
    dof: int
    p_value: float
    std_px: float
    limit_px: float
    freed: bool
    forced: bool = False
    note: str = ""

    @property
    def passes(self) -> bool:
        return bool(self.p_value < ALPHA and self.std_px <= self.limit_px)

    def reason(self) -> str:
        label = ", ".join(self.names)
        if self.note:
            return f"{label}: {self.note}"
        if self.forced:
            return f"{label}: {'free' if self.freed else 'fixed'} by the options (--model, --fit-*)"
        test = (f"chi2 {self.chi2:.1f} on {self.dof} dof (p {_p(self.p_value)}), std"
                f" {self.std_px:.3g} px at the image edge (limit {self.limit_px:.2g})")
        if self.freed:
            return f"{label} freed: {test}"
        if self.p_value >= ALPHA:
            return f"{label} fixed: no significant gain, {test}"
        return f"{label} fixed: the data cannot pin it, {test}"


def _p(p: float) -> str:
    return "< 1e-16" if p < 1e-16 else f"{p:.2g}"


def edge_limit_px(size_px: Sequence[int]) -> float:
    """The largest std of a parameter's effect that means something [px]."""
    return max(MIN_LIMIT_PX, LIMIT_OF_DIAGONAL * float(np.hypot(*size_px)))


def farthest_radius(state: RigState, obs: Observations, sel: np.ndarray) -> np.ndarray:
    """(n_cams,) largest normalised radius |uv - pp| / f of each camera's used sightings."""
    cam = obs.cam[sel]
    r = np.linalg.norm(obs.uv_px[sel] - state.pp[cam], axis=1) / state.f[cam]
    out = np.zeros(len(state.names))
    np.maximum.at(out, cam, r)
    return out


def _effect_scale(names: tuple[str, ...], f: float, r: float) -> float:
    """px of image effect per unit of the group's parameters at radius r."""
    if names[0] == "cx":
        return 1.0
    if names[0] == "k2":
        return f * r ** 5
    return 3.0 * f * r ** 2


def score_tests(state: RigState, lin: Linearisation, obs: Observations, free: np.ndarray,
                allowed: np.ndarray, pixel_sigma: float) -> dict[tuple[int, tuple], Decision]:
    """Score test of every allowed candidate group not yet free, per camera.

    Args:
        state, lin: the solved state and its normal equations (honest weights).
        free: (C, 13) current free mask; allowed: (C, 13) parameters that may be freed.
        pixel_sigma: centroid noise per axis [px] the weights are built on.
    """
    C = len(state.names)
    groups = [(c, g) for c in range(C) for g in CANDIDATES
              if not free[c, INDEX[g[0]]] and allowed[c, INDEX[g[0]]]
              and (g[0] != "p1" or free[c, INDEX["cx"]])]
    if not groups:
        return {}
    ext = free.copy()
    for c, g in groups:
        ext[c, [INDEX[n] for n in g]] = True
    idx = np.flatnonzero(ext.reshape(-1))
    U, g_cam = lin.U[np.ix_(idx, idx)], lin.g_cam[idx]
    if lin.points_fixed:
        S, rhs = U, -g_cam
    else:
        S, rhs, _, _ = schur(U, lin.W, lin.V, g_cam, lin.g_point, idx)
    position = {int(k): i for i, k in enumerate(idx)}
    base = np.array([position[int(k)] for k in np.flatnonzero(free.reshape(-1))], dtype=int)
    q0 = _quadratic(S, rhs, base)[0]
    r_max = farthest_radius(state, obs, lin.sel)
    out = {}
    for c, g in groups:
        cols = np.array([position[c * P + INDEX[n]] for n in g])
        q, inv_diag = _quadratic(S, rhs, np.concatenate([base, cols]), len(cols))
        stat = max((q - q0) / pixel_sigma ** 2, 0.0)
        std = pixel_sigma * float(np.sqrt(np.max(np.clip(inv_diag, 0.0, None))))
        out[(c, g)] = Decision(g, stat, len(g), float(chi2.sf(stat, len(g))),
                               std * _effect_scale(g, float(state.f[c]), float(r_max[c])),
                               edge_limit_px(state.sizes[c]), freed=False)
    return out


def _quadratic(S: np.ndarray, rhs: np.ndarray, cols: np.ndarray, n_last: int = 0):
    """rhs^T S^-1 rhs over `cols`, and the diagonal of S^-1 for the last n_last of them."""
    A = S[np.ix_(cols, cols)]
    b = rhs[cols]
    scale = 1.0 / np.sqrt(np.maximum(np.diag(A), 1e-300))
    As = A * scale[:, None] * scale[None, :]
    k = len(cols)
    E = np.zeros((k, n_last))
    E[k - n_last:, :] = np.eye(n_last) * scale[k - n_last:, None]
    try:
        X = np.linalg.solve(As, np.column_stack([b * scale, E]))
    except np.linalg.LinAlgError:
        X = np.linalg.lstsq(As, np.column_stack([b * scale, E]), rcond=None)[0]
    q = float((b * scale) @ X[:, 0])
    inv_diag = np.array([scale[k - n_last + j] * X[k - n_last + j, 1 + j]
                         for j in range(n_last)])
    return q, inv_diag


@dataclass(frozen=True, eq=False)
class Selection:
    """The chosen models: free (C, 13) mask and the final decision per camera and group."""

    free: np.ndarray
    decisions: list[dict[tuple, Decision]]
    rounds: int


def select_models(free: np.ndarray, allowed: np.ndarray,
                  solve: Callable[[np.ndarray], tuple[RigState, Linearisation, float]],
                  obs: Observations,
                  start: tuple[RigState, Linearisation, float] | None = None
                  ) -> tuple[Selection, RigState, Linearisation, float]:
    """Free candidate groups round by round until the tests free nothing more.

    Args:
        free: (C, 13) starting mask (the base model and anything forced).
        allowed: (C, 13) candidate parameters that may be freed.
        solve: free mask -> (solved state, its linearisation, pixel sigma per axis).
        obs: the observations.
        start: (state, linearisation, sigma) of `free` already solved (None: solve it);
            it need not be converged, the test allows for the rest (its q0 term).

    Returns:
        (selection, state, linearisation, pixel sigma) of the last solve.
    """
    C = free.shape[0]
    freed_at: dict[tuple[int, tuple], Decision] = {}
    state, lin, sigma = solve(free) if start is None else start
    rounds = 0
    while True:
        tests = score_tests(state, lin, obs, free, allowed, sigma)
        chosen = []
        for c in range(C):
            passing = [g for g in CANDIDATES if (c, g) in tests and tests[(c, g)].passes]
            if passing:
                chosen.append((c, passing[0]))
        if not chosen or rounds >= MAX_ROUNDS:
            break
        free = free.copy()
        for c, g in chosen:
            free[c, [INDEX[n] for n in g]] = True
            d = tests[(c, g)]
            freed_at[(c, g)] = Decision(d.names, d.chi2, d.dof, d.p_value, d.std_px,
                                        d.limit_px, freed=True)
        rounds += 1
        state, lin, sigma = solve(free)
    decisions = []
    for c in range(C):
        mine = {}
        for g in CANDIDATES:
            if (c, g) in freed_at:
                mine[g] = freed_at[(c, g)]
            elif (c, g) in tests:
                mine[g] = tests[(c, g)]
        decisions.append(mine)
    return Selection(free, decisions, rounds), state, lin, sigma
