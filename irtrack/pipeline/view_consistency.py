"""What the tracker's n-view solve makes of each 2-D observation, and the thresholds of
its view-consistency test.

- `ViewErrors(n_cams, floor_px, scale)`: each camera's running median view error [px]
  (an exponential average of the per-set medians of the views used, weight 0.1) and the
  consistency thresholds max(floor_px, scale x that median) (n_cams,) [px]
  (triangulate.kernels.consistent_views; floor 0 = the test off);
- the role of each observation of a set (ROLE_FREE: no marker took it, ROLE_USED,
  ROLE_DROPPED: a marker's view the solve dropped, ROLE_PARTIAL: one the shape test left
  out, irtrack.pipeline.blob_shapes) and `flagged`, which adds them to the set's
  Detections as FLAG_UNCLAIMED / FLAG_INCONSISTENT / FLAG_PARTIAL.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from irtrack.records.detections import FLAG_INCONSISTENT, FLAG_PARTIAL, FLAG_UNCLAIMED

ROLE_FREE, ROLE_USED, ROLE_DROPPED, ROLE_PARTIAL = 0, 1, 2, 3
EWMA_WEIGHT = 0.1


class ViewErrors:
    """Per-camera running median view error and the consistency thresholds."""

    def __init__(self, n_cams: int, floor_px: float, scale: float):
        self.floor_px = float(floor_px)
        self.scale = float(scale)
        self.median_px = np.full(int(n_cams), np.nan)

    def thresholds_px(self) -> np.ndarray:
        """(n_cams,) consistency thresholds [px]; all 0 when the test is off."""
        if self.floor_px <= 0:
            return np.zeros(len(self.median_px))
        return np.maximum(self.floor_px, self.scale * np.nan_to_num(self.median_px))

    def watch(self, err_px: np.ndarray, used: np.ndarray) -> None:
        """Fold in one set's view errors err_px (n_cams, m) [px] of the used (n_cams, m)
        views (a camera with < 3 of them keeps its value): each camera's median, the
        middle one or two of its sorted used errors, as np.median."""
        n = used.sum(axis=1)
        rows = np.nonzero(n >= 3)[0]
        if len(rows) == 0:
            return
        e = np.sort(np.where(used[rows], err_px[rows], np.inf), axis=1)  # used first
        n = n[rows]
        m = 0.5 * (e[np.arange(len(rows)), (n - 1) // 2] + e[np.arange(len(rows)), n // 2])
        m[np.isnan(e).any(axis=1)] = np.nan  # as np.median of a NaN error
        old = self.median_px[rows]
        self.median_px[rows] = np.where(np.isnan(old), m,
                                        (1 - EWMA_WEIGHT) * old + EWMA_WEIGHT * m)


def mark_roles(roles: list, index: np.ndarray, claimed: np.ndarray, used: np.ndarray) -> None:
    """roles (per camera (n_c,) uint8) <- ROLE_USED / ROLE_DROPPED for the observations
    index (n_cams, m) that markers claimed (claimed (n_cams, m) bool), used (n_cams, m)
    telling which the solve kept."""
    for k, role in enumerate(roles):
        c = claimed[k]
        role[index[k, c]] = np.where(used[k, c], ROLE_USED, ROLE_DROPPED)


def flagged(make_detections: Callable[[], list], roles: list) -> Callable[[], list]:
    """make_detections with FLAG_INCONSISTENT on the dropped views, FLAG_PARTIAL on those the
    shape test left out and FLAG_UNCLAIMED on the observations no marker took."""
    def make() -> list:
        out = []
        for d, role in zip(make_detections(), roles, strict=True):
            extra = np.zeros(len(d), np.uint8)
            extra[: len(role)] = np.select(
                [role == ROLE_DROPPED, role == ROLE_FREE, role == ROLE_PARTIAL],
                [FLAG_INCONSISTENT, FLAG_UNCLAIMED, FLAG_PARTIAL], 0)
            out.append(replace(d, flags=d.flags | extra))
        return out
    return make
