"""Gating by predictions (tracking): predicted 3-D marker positions are projected into every
view and claim the nearest observation inside a gate, one-to-one; only what is left over goes
to correspond.search.correspond.

- `match_predictions`: the numpy form (scipy's linear_sum_assignment per camera);
- `claim_predictions`: the same claims in compiled code (prediction_kernels), the one-to-one
  resolution of two predictions claiming one observation left to numpy (rare).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from irtrack.correspond.prediction_kernels import claim_nearest, gather_claims
from irtrack.records.rig import RigArrays


@dataclass(frozen=True, eq=False)
class PredictionMatch:
    """Observations claimed by predicted points.

    Attributes:
        normalised: (n_cams, m, 2) the claimed observation of each prediction, NaN if none.
        index: (n_cams, m) int64 observation index; valid where `matched`.
        matched: (n_cams, m) bool.
        taken: (n_cams, max_n) bool, observations claimed by some prediction
            (max_n = the largest observation count of a camera).
    """

    normalised: np.ndarray
    index: np.ndarray
    matched: np.ndarray
    taken: np.ndarray


def stack_observations(observations: list[np.ndarray]) -> np.ndarray:
    """C arrays (n_k, 2) -> (C, max_n, 2), NaN-padded."""
    n = max((len(o) for o in observations), default=0)
    out = np.full((len(observations), n, 2), np.nan)
    for k, o in enumerate(observations):
        out[k, : len(o)] = o
    return out


def match_predictions(
    rig: RigArrays, observations: list[np.ndarray] | np.ndarray, predicted_world_mm: np.ndarray,
    gate_px: float | np.ndarray,
) -> PredictionMatch:
    """Claim, per camera, the nearest observation of each predicted point within a gate.

    One-to-one per camera: when two predictions claim the same observation, that
    camera is solved by `scipy.optimize.linear_sum_assignment` on the gated
    distances. NaN predictions claim nothing. Cost O(C m n) distances, no search.
    (`claim_predictions` is the same in compiled code, the tracker's per-set path.)

    Args:
        rig: stacked cameras.
        observations: C arrays (n_k, 2) of ideal normalised coordinates, or their
            `stack_observations` (C, max_n, 2).
        predicted_world_mm: (m, 3) predictions [mm], NaN where none.
        gate_px: scalar or (m,) gate radius, undistorted pixels [px].
    """
    obs = observations if isinstance(observations, np.ndarray) else \
        stack_observations(observations)
    n_cams, n_max = obs.shape[:2]
    m = len(predicted_world_mm)
    if n_max == 0 or m == 0:
        return _no_match(n_cams, m, n_max)
    proj = rig.project_normalised(predicted_world_mm)  # (C, m, 2)
    dx = proj[:, :, 0, None] - obs[:, None, :, 0]
    dy = proj[:, :, 1, None] - obs[:, None, :, 1]
    d2 = dx * dx + dy * dy  # (C, m, n_max) normalised^2
    d2[np.isnan(d2)] = np.inf
    nearest = np.argmin(d2, axis=2)
    best = d2.min(axis=2)
    gate_n = np.asarray(gate_px, dtype=np.float64) / rig.focal_px[:, None]  # (C, m) or (C, 1)
    ok = best <= gate_n**2
    flat = (nearest + n_max * np.arange(n_cams)[:, None])[ok]
    counts = np.bincount(flat, minlength=n_cams * n_max).reshape(n_cams, n_max)
    for k in np.flatnonzero(counts.max(axis=1, initial=0) > 1):
        _one_to_one(d2[k], np.broadcast_to(gate_n[k], (m,)), ok[k], nearest[k])
    return _claimed(obs, nearest, ok)


def claim_predictions(rig: RigArrays, obs: np.ndarray, predicted_world_mm: np.ndarray,
                      gate_px: np.ndarray) -> PredictionMatch:
    """`match_predictions` with the nearest observations found and gathered in compiled
    code (prediction_kernels.claim_nearest, gather_claims; the same claims), obs (C, max_n, 2)
    stacked, gate_px (m,) [px]; a camera where two predictions claim one observation is
    made one-to-one by linear_sum_assignment as there."""
    n_cams, n_max = obs.shape[:2]
    m = len(predicted_world_mm)
    if n_max == 0 or m == 0:
        return _no_match(n_cams, m, n_max)
    points = np.ascontiguousarray(predicted_world_mm, dtype=np.float64)
    gate = np.ascontiguousarray(gate_px, dtype=np.float64)
    if gate.shape != (m,):
        gate = np.ascontiguousarray(np.broadcast_to(gate, (m,)))
    nearest = np.empty((n_cams, m), np.int64)
    ok = np.empty((n_cams, m), bool)
    claims = np.empty((n_cams, n_max), np.int64)
    claim_nearest(rig.extrinsics, rig.focal_px, obs, points, gate, nearest, ok, claims)
    if claims.max() > 1:
        proj = rig.project_normalised(points)
        for k in np.flatnonzero(claims.max(axis=1) > 1):
            d2 = ((proj[k, :, None, :] - obs[k, None, :, :]) ** 2).sum(axis=2)
            d2[np.isnan(d2)] = np.inf
            _one_to_one(d2, gate / rig.focal_px[k], ok[k], nearest[k])
    normalised = np.empty((n_cams, m, 2))
    taken = np.empty((n_cams, n_max), bool)
    gather_claims(obs, nearest, ok, normalised, taken)
    return PredictionMatch(normalised, nearest, ok, taken)


def _no_match(n_cams: int, m: int, n_max: int) -> PredictionMatch:
    return PredictionMatch(np.full((n_cams, m, 2), np.nan), np.zeros((n_cams, m), np.int64),
                           np.zeros((n_cams, m), bool), np.zeros((n_cams, n_max), bool))


def _one_to_one(d2: np.ndarray, gate_n: np.ndarray, ok: np.ndarray, nearest: np.ndarray):
    """One camera's claims made one-to-one: d2 (m, n) squared distances (inf where
    undefined), gate_n (m,) normalised gates; ok, nearest (m,) rewritten in place by
    linear_sum_assignment on the gated distances."""
    cost = np.where(d2 <= gate_n[:, None] ** 2, d2, np.inf)
    rows = np.flatnonzero(np.isfinite(cost).any(axis=1))
    cols = np.flatnonzero(np.isfinite(cost).any(axis=0))
    sub = cost[np.ix_(rows, cols)]
    r, c = linear_sum_assignment(np.where(np.isfinite(sub), sub, 1e12))
    good = np.isfinite(sub[r, c])
    ok[:] = False
    ok[rows[r[good]]] = True
    nearest[rows[r[good]]] = cols[c[good]]


def _claimed(obs: np.ndarray, nearest: np.ndarray, ok: np.ndarray) -> PredictionMatch:
    n_cams, n_max = obs.shape[:2]
    out = obs[np.arange(n_cams)[:, None], nearest]
    out[~ok] = np.nan
    taken = np.zeros((n_cams, n_max), bool)
    taken[np.nonzero(ok)[0], nearest[ok]] = True
    return PredictionMatch(out, nearest, ok, taken)
