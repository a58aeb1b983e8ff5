"""Identification with no prior: known marker sets found among unlabeled 3-D points.

    points (m, 3) [mm], any order, with strays and reflections among them
      -> distance signatures: every triple of a set's markers (a, b, c) against every
         triple of points (i, j, k) whose three distances match within the markers'
         tolerances (|d_ij - d_ab| <= tol_a + tol_b, ...), in one compiled pass
      -> a rigid fit of each candidate triangle (irtrack.body.geometry.kabsch, batched)
      -> verification: every marker of the set moved by that fit, claimed by the nearest
         point within its tolerance; hypotheses ranked by markers explained, then RMS
      -> the best hypothesis refitted on all its markers (robust: markers beyond tolerance
         after the refit are dropped), sets chosen greedily, each point used once; a match
         of only 3 markers must also fit within a tenth of the tolerance (RMS).

A view of >= 3 of a set's markers suffices (partial views); several bodies are found in
one call. Sets that explain the same points equally well (a partial view of two
near-identical sets) are reported in `BodyMatch.ambiguous_with`; the tracker then decides
by its prediction (`priors`).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from numba import njit

from irtrack.body.geometry import kabsch
from irtrack.records.marker_set import MarkerSet

MIN_MARKERS = 3
HUBER_MM = 0.05  # scale of the robust final fit: about the noise of a triangulated marker
IRLS_STEPS = 3
# a fit of only 3 markers has 3 degrees of freedom of residual: chance triangles among
# strays fit within tolerance too, so 3 markers must also fit within a tenth of it (RMS;
# a true view fits to the marker noise, ~0.03 mm)
THREE_MARKER_RMS = 0.1


@dataclass(frozen=True, eq=False)
class BodyMatch:
    """One set found among the points.

    Attributes:
        set_index: index of the set in the list searched.
        point_of_marker: (n,) int64, the point of each marker, -1 where unseen.
        R_world_from_body: (3, 3); t_mm: (3,) the pose (p_world = R p_body + t).
        rms_mm: RMS residual over the markers used [mm].
        ambiguous_with: indices of other sets that explain the same points as well.
    """

    set_index: int
    point_of_marker: np.ndarray
    R_world_from_body: np.ndarray
    t_mm: np.ndarray
    rms_mm: float
    ambiguous_with: tuple[int, ...] = ()

    @property
    def n_markers(self) -> int:
        return int(np.count_nonzero(self.point_of_marker >= 0))


class SetIndex:
    """The precomputed distance signatures of a list of rigid marker sets.

    Attributes:
        sets: the rigid parts of the sets (MarkerSet.rigid_part).
        triples: (T, 4) int64 rows (set, a, b, c) of every marker triple of every set.
        triple_mm: (T, 3) distances d_ab, d_ac, d_bc [mm]; triple_tol_mm: (T, 3) their
            tolerances (sums of the two markers').
        body_mm: (n_sets, n_max, 3) markers padded with NaN; tol_mm: (n_sets, n_max).
    """

    def __init__(self, sets: list[MarkerSet]):
        self.sets = [s.rigid_part() for s in sets]
        rows, dist, tol = [], [], []
        for s_i, s in enumerate(self.sets):
            D = np.linalg.norm(s.body_mm[:, None] - s.body_mm[None], axis=-1)
            T = s.tolerance_mm[:, None] + s.tolerance_mm[None]
            for a, b, c in combinations(range(len(s)), 3):
                rows.append((s_i, a, b, c))
                dist.append((D[a, b], D[a, c], D[b, c]))
                tol.append((T[a, b], T[a, c], T[b, c]))
        self.triples = np.array(rows, np.int64).reshape(-1, 4)
        self.triple_mm = np.array(dist, np.float64).reshape(-1, 3)
        self.triple_tol_mm = np.array(tol, np.float64).reshape(-1, 3)
        n_max = max(len(s) for s in self.sets)
        self.body_mm = np.full((len(self.sets), n_max, 3), np.nan)
        self.tol_mm = np.full((len(self.sets), n_max), np.nan)
        for s_i, s in enumerate(self.sets):
            self.body_mm[s_i, : len(s)] = s.body_mm
            self.tol_mm[s_i, : len(s)] = s.tolerance_mm


def identify(points_world_mm: np.ndarray, index: SetIndex, wanted=None,
             priors: dict | None = None, max_hypotheses: int = 4096) -> list[BodyMatch]:
    """The sets of `index` (only those in `wanted`, default all) found among the points.

    Args:
        points_world_mm: (m, 3) unlabeled points [mm]; NaN rows are ignored.
        index: SetIndex of the known sets.
        wanted: iterable of set indices to look for (None = all).
        priors: set index -> (expected pivot position (3,) [mm], radius [mm]): a
            hypothesis inside the radius wins ties of markers explained.
        max_hypotheses: cap on candidate triangles (the first found are kept).
    Returns:
        BodyMatch per set found (>= 3 markers within tolerance), best first.
    """
    P = np.asarray(points_world_mm, dtype=np.float64).reshape(-1, 3)
    ok = np.isfinite(P).all(axis=1)
    m = len(P)
    wanted = range(len(index.sets)) if wanted is None else list(wanted)
    rows = np.flatnonzero(np.isin(index.triples[:, 0], np.asarray(list(wanted), np.int64)))
    if m < MIN_MARKERS or not len(rows):
        return []
    D = np.linalg.norm(P[:, None] - P[None], axis=-1)
    D[~ok] = np.nan
    D[:, ~ok] = np.nan
    cand = _candidate_triangles(D, index.triples[rows], index.triple_mm[rows],
                                index.triple_tol_mm[rows], max_hypotheses)
    if not len(cand):
        return []
    tri = index.triples[rows][cand[:, 0]]  # (K, 4) set, a, b, c
    s_of = tri[:, 0]
    A = index.body_mm[s_of[:, None], tri[:, 1:]]  # (K, 3, 3)
    R, t = kabsch(A, P[cand[:, 1:]])
    nearest, dist = _nearest_points(index.body_mm, s_of, R, t, P)  # (K, n_max) each
    inlier = dist <= index.tol_mm[s_of]  # NaN padding: False
    n_in = inlier.sum(axis=1)
    rms = np.sqrt(np.where(inlier, dist**2, 0.0).sum(axis=1) / np.maximum(n_in, 1))
    far = np.zeros(len(cand))
    if priors:
        pivots = np.array([index.sets[s].pivot_mm for s in s_of])
        pos = (R @ pivots[..., None])[..., 0] + t
        for s, (where, radius) in priors.items():
            sel = s_of == s
            far[sel] = np.linalg.norm(pos[sel] - np.asarray(where), axis=1) > radius
    order = np.lexsort((rms, far, -n_in))
    best_of: dict[int, int] = {}  # each set's best hypothesis
    for h in order:
        best_of.setdefault(int(s_of[h]), int(h))
    claimed = np.zeros(m, bool)
    done: dict[int, BodyMatch] = {}
    for h in order:
        s = int(s_of[h])
        if n_in[h] < MIN_MARKERS:
            break
        if s in done:
            continue
        pts = np.where(inlier[h], nearest[h], -1)[: len(index.sets[s])]
        used = pts[pts >= 0]
        if claimed[used].any() or len(set(used.tolist())) < len(used):
            continue
        match = refine(P, index.sets[s], s, pts, claimed)
        if match is None or (match.n_markers == MIN_MARKERS and match.rms_mm > THREE_MARKER_RMS
                             * float(np.mean(index.sets[s].tolerance_mm))):
            continue
        same = tuple(o for o, g in best_of.items() if o != s and o not in done
                     and n_in[g] == n_in[h]
                     and set(nearest[g][inlier[g]].tolist()) == set(used.tolist()))
        done[s] = BodyMatch(s, match.point_of_marker, match.R_world_from_body, match.t_mm,
                            match.rms_mm, same)
        claimed[match.point_of_marker[match.point_of_marker >= 0]] = True
    return sorted(done.values(), key=lambda b: (-b.n_markers, b.rms_mm))


def refine(points: np.ndarray, s: MarkerSet, set_index: int, point_of_marker: np.ndarray,
           claimed: np.ndarray | None = None) -> BodyMatch | None:
    """Refit a set on its claimed points; pick up markers within tolerance of the refit and
    drop those beyond it (worst first) while >= 3 remain. None when no fit of >= 3 markers
    brings every marker used within its tolerance."""
    pts = point_of_marker.copy()
    free = np.ones(len(points), bool) if claimed is None else ~claimed
    for _ in range(3):
        used = np.flatnonzero(pts >= 0)
        if len(used) < MIN_MARKERS:
            return None
        R, t = kabsch(s.body_mm[used], points[pts[used]])
        moved = s.body_mm @ R.T + t
        resid = np.linalg.norm(moved[used] - points[pts[used]], axis=1)
        worst = int(np.argmax(resid / s.tolerance_mm[used]))
        if resid[worst] > s.tolerance_mm[used[worst]]:
            pts[used[worst]] = -1
            continue
        # markers not used yet: the nearest free point within tolerance
        taken = np.zeros(len(points), bool)
        taken[pts[used]] = True
        grew = False
        for i in np.flatnonzero(pts < 0):
            dd = np.linalg.norm(points - moved[i], axis=1)
            dd[~free | taken | ~np.isfinite(dd)] = np.inf
            j = int(np.argmin(dd))
            if dd[j] <= s.tolerance_mm[i]:
                pts[i], taken[j], grew = j, True, True
        if not grew:
            return _robust(s, set_index, pts, points)
    used = np.flatnonzero(pts >= 0)
    if len(used) < MIN_MARKERS:
        return None
    R, t = kabsch(s.body_mm[used], points[pts[used]])
    resid = np.linalg.norm(s.body_mm[used] @ R.T + t - points[pts[used]], axis=1)
    if (resid > s.tolerance_mm[used]).any():
        return None
    return _robust(s, set_index, pts, points)


def _robust(s: MarkerSet, set_index: int, pts: np.ndarray, points: np.ndarray) -> BodyMatch:
    """The final fit of the markers used, each within tolerance: with >= 4 markers, Huber
    weights (scale HUBER_MM, the marker noise) by iteratively reweighted Kabsch, so that one
    marker a merged blob biased by a few tenths of a millimetre does not tilt the pose; RMS of
    the unweighted residuals."""
    used = np.flatnonzero(pts >= 0)
    a, b = s.body_mm[used], points[pts[used]]
    R, t = kabsch(a, b)
    if len(used) > MIN_MARKERS:
        for _ in range(IRLS_STEPS):
            r = np.linalg.norm(a @ R.T + t - b, axis=1)
            R, t = kabsch(a, b, np.minimum(1.0, HUBER_MM / np.maximum(r, 1e-12)))
    r = np.linalg.norm(a @ R.T + t - b, axis=1)
    return BodyMatch(set_index, pts, R, t, float(np.sqrt(np.mean(r**2))))


@njit(cache=True)
def _candidate_triangles(D, triples, triple_mm, triple_tol_mm, max_out):
    """(K, 4) rows (triple row, i, j, k): point triples whose distances D (m, m) [mm] (NaN
    for unusable points) match a set triple's (d_ab, d_ac, d_bc) within its tolerances."""
    m = D.shape[0]
    out = np.empty((max_out, 4), np.int64)
    n = 0
    for r in range(triples.shape[0]):
        dab, dac, dbc = triple_mm[r, 0], triple_mm[r, 1], triple_mm[r, 2]
        tab, tac, tbc = triple_tol_mm[r, 0], triple_tol_mm[r, 1], triple_tol_mm[r, 2]
        for i in range(m):
            for j in range(m):
                if j == i or not abs(D[i, j] - dab) <= tab:
                    continue
                for k in range(m):
                    if k == i or k == j:
                        continue
                    if abs(D[i, k] - dac) <= tac and abs(D[j, k] - dbc) <= tbc:
                        if n == max_out:
                            return out[:n]
                        out[n, 0], out[n, 1], out[n, 2], out[n, 3] = r, i, j, k
                        n += 1
    return out[:n]


@njit(cache=True)
def _nearest_points(body_mm, s_of, R, t, P):
    """For hypothesis h (set s_of[h], pose R[h], t[h]): each marker of body_mm (n_sets,
    n_max, 3) (NaN padded) moved to the world, its nearest point of P (m, 3) and the
    distance [mm] (inf for padding) -> (nearest (K, n_max) int64, dist (K, n_max))."""
    K, n_max, m = s_of.shape[0], body_mm.shape[1], P.shape[0]
    nearest = np.zeros((K, n_max), np.int64)
    dist = np.full((K, n_max), np.inf)
    for h in range(K):
        for q in range(n_max):
            b = body_mm[s_of[h], q]
            if np.isnan(b[0]):
                continue
            x = R[h, 0, 0] * b[0] + R[h, 0, 1] * b[1] + R[h, 0, 2] * b[2] + t[h, 0]
            y = R[h, 1, 0] * b[0] + R[h, 1, 1] * b[1] + R[h, 1, 2] * b[2] + t[h, 1]
            z = R[h, 2, 0] * b[0] + R[h, 2, 1] * b[1] + R[h, 2, 2] * b[2] + t[h, 2]
            best = np.inf
            for j in range(m):
                d2 = (P[j, 0] - x) ** 2 + (P[j, 1] - y) ** 2 + (P[j, 2] - z) ** 2
                if d2 < best:  # NaN points never win
                    best, nearest[h, q] = d2, j
            dist[h, q] = np.sqrt(best)
    return nearest, dist
