"""Labeling 3-D points against the marker layout.

- `label_acquire`: first frame (or after losing the wing). The wing-box triad
  labels itself (its three distances differ); a rigid fit of its nominal F_B
  coordinates places every nominal marker in the world, and
  `scipy.optimize.linear_sum_assignment` assigns the 3-D points to markers inside
  a gate. Points that match no marker (ghosts) stay unlabeled.
- `assign_3d`: gated one-to-one assignment of unlabeled points to predictions.

Missing positions are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from irtrack.body.bodyframe import check_body_frame_markers
from irtrack.body.geometry import rigid_fit
from irtrack.records.markers import MarkerLayout


# ---------------------------------------------------------------- acquisition
def triad_candidates(points_world_mm: np.ndarray, layout: MarkerLayout, tol_mm: float):
    """Ordered point triplets (q, 3) whose pairwise distances match the F_B triad's.

    Row r holds the point indices of body_frame_markers[0], [1], [2].
    """
    bf = layout.body_mm[layout.body_frame_indices[:3]]
    d01, d02, d12 = (np.linalg.norm(bf[a] - bf[b]) for a, b in ((0, 1), (0, 2), (1, 2)))
    P = points_world_mm
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    i, j = np.nonzero(np.abs(D - d01) < tol_mm)
    if not len(i):
        return np.zeros((0, 3), np.int64)
    ok = (np.abs(D[i] - d02) < tol_mm) & (np.abs(D[j] - d12) < tol_mm)  # (q, p)
    q, k = np.nonzero(ok)
    return np.stack([i[q], j[q], k], axis=1)


@dataclass(frozen=True, eq=False)
class Labels:
    """Which 3-D point is which marker.

    Attributes:
        point_of_marker: (n_markers,) int64 index into the points; valid where `found`.
        found: (n_markers,) bool.
        R_world_from_body, r_BC_mm: the triad fit used (acquisition), or None.
    """

    point_of_marker: np.ndarray
    found: np.ndarray
    R_world_from_body: np.ndarray | None = None
    r_BC_mm: np.ndarray | None = None

    def positions(self, points_world_mm: np.ndarray) -> np.ndarray:
        """(n_markers, 3) labeled positions, NaN where not found."""
        out = np.full((len(self.found), 3), np.nan)
        out[self.found] = points_world_mm[self.point_of_marker[self.found]]
        return out


def assign_gated(cost: np.ndarray, gate: np.ndarray | float):
    """One-to-one assignment (rows -> cols) minimising the summed cost, entries above
    `gate` (scalar or per row) forbidden. Returns (rows, cols) of the accepted pairs."""
    gate = np.broadcast_to(np.asarray(gate, dtype=np.float64)[..., None]
                           if np.ndim(gate) else gate, cost.shape)
    allowed = np.isfinite(cost) & (cost <= gate)
    if not allowed.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    big = 1e6 * (np.nanmax(np.where(allowed, cost, 0.0)) + 1.0)
    r, c = linear_sum_assignment(np.where(allowed, cost, big))
    keep = allowed[r, c]
    return r[keep], c[keep]


def label_acquire(
    points_world_mm: np.ndarray,
    layout: MarkerLayout,
    reference_body_mm: np.ndarray | None = None,
    triad_tol_mm: float = 3.0,
    gate_mm: float = 40.0,
) -> Labels:
    """Label unlabeled 3-D points with no prior: wing-box triad, then nominal layout.

    Every triplet matching the triad's distances is tried; its rigid fit maps the
    reference F_B positions (default the nominal `layout.body_mm`) into the world
    and the points are assigned to markers within `gate_mm`. The triplet that labels
    most markers (then: smallest summed distance) wins.

    Args:
        points_world_mm: (p, 3) points [mm] (rows with NaN are ignored).
        layout: the marker layout.
        reference_body_mm: (n_markers, 3) F_B positions to match against.
        triad_tol_mm: tolerance on each triad distance [mm].
        gate_mm: max distance of a point from its marker's expected position [mm].
    Returns:
        Labels (empty when no triad is found).
    """
    check_body_frame_markers(layout)
    n = len(layout)
    empty = Labels(np.zeros(n, np.int64), np.zeros(n, bool))
    P = np.asarray(points_world_mm, dtype=np.float64)
    finite = np.all(np.isfinite(P), axis=1)
    if finite.sum() < 3:
        return empty
    where = np.flatnonzero(finite)
    P = P[finite]
    ref = layout.body_mm if reference_body_mm is None else reference_body_mm
    bf = layout.body_frame_indices[:3]
    best, best_score = empty, (0, 0.0)
    for trio in triad_candidates(P, layout, triad_tol_mm):
        R, t = rigid_fit(layout.body_mm[bf], P[trio])
        expected = ref @ R.T + t  # (n, 3)
        cost = np.linalg.norm(expected[:, None] - P[None], axis=2)
        cost[bf, :] = np.inf
        cost[bf, trio] = 0.0  # the triad is labeled by its distances
        r, c = assign_gated(cost, gate_mm)
        score = (len(r), -float(cost[r, c].sum()))
        if score > best_score:
            pom = np.zeros(n, np.int64)
            found = np.zeros(n, bool)
            pom[r] = where[c]
            found[r] = True
            best, best_score = Labels(pom, found, R, t), score
    return best


# ---------------------------------------------------------------- Kalman filters
def assign_3d(
    predicted_world_mm: np.ndarray, points_world_mm: np.ndarray, gate_mm: np.ndarray | float
):
    """Gated one-to-one assignment of points (p, 3) to predictions (n, 3) [mm].

    Returns (marker indices, point indices) of the accepted pairs; NaN predictions
    or points take part in nothing.
    """
    if not len(predicted_world_mm) or not len(points_world_mm):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    cost = np.linalg.norm(predicted_world_mm[:, None] - points_world_mm[None], axis=2)
    return assign_gated(cost, gate_mm)
