"""A marker set from a static capture: the markers inside a box, averaged over frame sets.

    per frame set: the unlabeled points (irtrack.bodies.points), those inside the box
      -> the frame sets that show the most common count of points (a marker that flickers,
         a stray that comes and goes, do not enter)
      -> each point matched to the first such set's nearest (within MATCH_MM)
      -> the mean position of each marker over the sets [mm]

Body coordinates: origin at the markers' centroid, axes parallel to the world's (as
Motive creates a rigid body); pivot at the origin. Markers named m1.. in order of x, then
y, then z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irtrack.records.errors import ConfigError, FrameError
from irtrack.records.marker_set import DEFAULT_TOLERANCE_MM, MarkerSet

MATCH_MM = 3.0


@dataclass(frozen=True)
class Capture:
    """What `create_set` measured.

    Attributes:
        marker_set: the new set.
        world_mm: (n, 3) the markers' mean world positions [mm].
        spread_mm: (n,) RMS distance of a marker's samples from its mean [mm].
        frames_used: frame sets averaged; frames_seen: frame sets read.
    """

    marker_set: MarkerSet
    world_mm: np.ndarray
    spread_mm: np.ndarray
    frames_used: int
    frames_seen: int


def parse_box(text: str) -> tuple[np.ndarray, np.ndarray]:
    """"X0,Y0,Z0:X1,Y1,Z1" [mm] -> (low (3,), high (3,)); ConfigError naming the fix."""
    try:
        a, b = text.split(":")
        lo, hi = np.array([float(v) for v in a.split(",")]), np.array(
            [float(v) for v in b.split(",")])
    except ValueError:
        lo = hi = np.zeros(0)
    if lo.shape != (3,) or hi.shape != (3,) or not np.isfinite([*lo, *hi]).all():
        raise ConfigError(f"--box {text!r}: expected X0,Y0,Z0:X1,Y1,Z1 in mm, e.g."
                          " --box -100,-100,-80:100,100,60")
    return np.minimum(lo, hi), np.maximum(lo, hi)


def create_set(point_sets, box: tuple[np.ndarray, np.ndarray], name: str,
               tolerance_mm: float = DEFAULT_TOLERANCE_MM) -> Capture:
    """A MarkerSet from the (m_k, 3) point arrays [mm] of a static capture's frame sets."""
    lo, hi = box
    inside = []
    for P in point_sets:
        P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
        inside.append(P[np.all((P >= lo) & (P <= hi), axis=1)])
    counts = np.array([len(p) for p in inside])
    if not len(counts) or counts.max() < 3:
        raise FrameError(f"the box {lo.tolist()}:{hi.tolist()} mm holds"
                         f" {counts.max(initial=0)} points in the best of {len(counts)} frame"
                         " sets; a body needs >= 3 markers: widen the box or check the"
                         " calibration")
    n = int(np.bincount(counts).argmax()) if np.bincount(counts).argmax() >= 3 else counts.max()
    chosen = [p for p in inside if len(p) == n]
    ref = chosen[0][np.lexsort(chosen[0].T[::-1])]
    samples = np.full((len(chosen), n, 3), np.nan)
    for f, p in enumerate(chosen):
        d = np.linalg.norm(ref[:, None] - p[None], axis=-1)
        j = d.argmin(axis=1)
        ok = (d[np.arange(n), j] <= MATCH_MM) & (np.bincount(j, minlength=n)[j] == 1)
        samples[f, ok] = p[j[ok]]
    world = np.nanmean(samples, axis=0)
    spread = np.sqrt(np.nanmean(np.sum((samples - world) ** 2, axis=-1), axis=0))
    body = world - world.mean(axis=0)
    names = tuple(f"m{i + 1}" for i in range(n))
    s = MarkerSet(name, names, body, tolerance_mm, True, np.zeros(3))
    return Capture(s, world, spread, len(chosen), len(counts))
