"""Is a marker set usable? Symmetry (pose ambiguous) and likeness to other sets (identity
ambiguous).

- Symmetric: a relabelling of the set's rigid markers other than the identity that a
  proper rigid motion reproduces within the markers' tolerances. Its pose then has two
  (or more) equally good answers: the set is refused (`Uniqueness.refused`).
- Too like another set: >= 3 of its markers fit >= 3 of the other set's by a rigid
  motion within the tolerances (found by the identification itself, the other set's
  markers taken as points). A view of only those markers cannot tell the two bodies
  apart; with every marker in common the sets are the same body. Warned, with the
  markers and distances, since tracking keeps identity by prediction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from irtrack.bodies.identify import SetIndex, identify
from irtrack.body.geometry import kabsch
from irtrack.records.marker_set import MarkerSet

MAX_PERMUTATIONS = 10_000  # relabellings examined per set before the search stops


@dataclass(frozen=True)
class Uniqueness:
    """The report of one set.

    Attributes:
        name: the set's name.
        symmetric: one line per relabelling that reproduces the set (empty: none).
        similar: one line per other set that shares >= 3 markers within tolerance.
        shared: other set name -> markers shared.
    """

    name: str
    symmetric: list[str] = field(default_factory=list)
    similar: list[str] = field(default_factory=list)
    shared: dict = field(default_factory=dict)

    @property
    def refused(self) -> bool:
        return bool(self.symmetric)

    def lines(self) -> list[str]:
        out = [f"{self.name}: refused, symmetric (pose ambiguous): {s}" for s in self.symmetric]
        out += [f"{self.name}: warning, {s}" for s in self.similar]
        return out or [f"{self.name}: unique (no symmetry, no other set shares >= 3 markers)"]


def check_sets(sets: list[MarkerSet], known: list[MarkerSet] = ()) -> list[Uniqueness]:
    """The report of each of `sets`, compared with each other and with `known`."""
    return [check_set(s, [o for o in [*sets, *known] if o is not s and o.name != s.name])
            for s in sets]


def check_set(s: MarkerSet, others: list[MarkerSet] = ()) -> Uniqueness:
    """The report of set `s` against the sets `others`."""
    report = Uniqueness(s.name)
    r = s.rigid_part()
    for perm in _symmetries(r):
        moved = [(r.names[i], r.names[j]) for i, j in enumerate(perm) if i != j]
        D = _distances(r.body_mm)
        pairs, seen = [], set()
        for a in range(len(r)):
            for b in range(a + 1, len(r)):
                image = frozenset((perm[a], perm[b]))
                if image != {a, b} and image not in seen:
                    pairs.append((a, b))
                    seen.add(frozenset((a, b)))
        pairs = pairs[:3]
        report.symmetric.append(
            "relabelling " + ", ".join(f"{a}->{b}" for a, b in moved)
            + " fits within tolerance; distances "
            + ", ".join(f"{r.names[a]}-{r.names[b]} {D[a, b]:.2f} mm ="
                        f" {r.names[perm[a]]}-{r.names[perm[b]]} {D[perm[a], perm[b]]:.2f} mm"
                        for a, b in pairs)
            + "; move or add a marker so that no two distances match")
        break  # one is reason enough
    for o in others:
        shared = _shared(r, o.rigid_part())
        if shared is None:
            continue
        pairs, resid = shared
        report.shared[o.name] = len(pairs)
        full = len(pairs) in (len(r), len(o.rigid_part()))
        D, Do = _distances(r.body_mm), _distances(o.rigid_part().body_mm)
        names_o = o.rigid_part().names
        detail = ", ".join(
            f"{r.names[a]}-{r.names[b]} {D[a, b]:.2f} mm vs"
            f" {names_o[pa]}-{names_o[pb]} {Do[pa, pb]:.2f} mm"
            for (a, pa), (b, pb) in zip(pairs[:-1], pairs[1:], strict=True))
        report.similar.append(
            f"too like '{o.name}' (identity ambiguous): {len(pairs)} markers fit within"
            f" {resid:.2f} mm RMS ({detail})"
            + ("; every marker in common: the same body" if full else
               "; a view of only those markers cannot tell the two apart"))
    return report


def _distances(p: np.ndarray) -> np.ndarray:
    return np.linalg.norm(p[:, None] - p[None], axis=-1)


def _symmetries(s: MarkerSet) -> list[tuple[int, ...]]:
    """Relabellings (not the identity) that a proper rigid motion reproduces within the
    tolerances: a backtracking search over distance-preserving maps, each checked by a
    rigid fit."""
    D = _distances(s.body_mm)
    T = s.tolerance_mm[:, None] + s.tolerance_mm[None]
    n = len(s)
    found: list[tuple[int, ...]] = []
    perm: list[int] = []
    budget = [MAX_PERMUTATIONS]

    def grow() -> None:
        if found or budget[0] <= 0:
            return
        i = len(perm)
        if i == n:
            budget[0] -= 1
            p = tuple(perm)
            if p != tuple(range(n)):
                R, t = kabsch(s.body_mm, s.body_mm[list(p)])
                resid = np.linalg.norm(s.body_mm @ R.T + t - s.body_mm[list(p)], axis=1)
                if (resid <= s.tolerance_mm).all():
                    found.append(p)
            return
        for j in range(n):
            if j in perm:
                continue
            if all(abs(D[i, k] - D[j, perm[k]]) <= T[i, k] for k in range(i)):
                perm.append(j)
                grow()
                perm.pop()

    grow()
    return found


def _shared(a: MarkerSet, b: MarkerSet):
    """([(marker of a, marker of b)], RMS [mm]) of the largest rigid match of >= 3 of a's
    markers onto b's, or None."""
    loose = MarkerSet(a.name, a.names, a.body_mm, a.tolerance_mm + b.tolerance_mm.max(),
                      a.rigid, a.pivot_mm)
    found = identify(b.body_mm, SetIndex([loose]))
    if not found:
        return None
    m = found[0]
    pairs = [(i, int(j)) for i, j in enumerate(m.point_of_marker) if j >= 0]
    return pairs, m.rms_mm
