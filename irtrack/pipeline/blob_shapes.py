"""The shape and flux test of a marker's blob in each camera against its recent history.

A partly hidden LED (a strut, a cable, the wing's own edge across its image) leaves a blob
whose centroid is biased, and a marker seen by three cameras cannot tell the bad view by
geometry alone. Its blob's area and roundness (minor / major axis) change when part of it
goes dark, while an LED's image changes slowly with the pose. `BlobShapes` keeps, per
camera and marker, an exponential average (weight RATE) of the area and roundness of the
views the solve used; a view whose area is outside AREA x that reference or whose roundness
is outside ROUNDNESS x it (after WARMUP sets) is "partial", and left out of the solve of a
marker with 3 views when >= 2 remain (detections flag `partial`; with 4 or more views the
view-consistency test finds the off one, irtrack.triangulate.kernels.consistent_views).
Measured on rendered harsh frames (irtrack-synth --optics harsh, 40 sets, the true blob
hidden fractions): against a per-view median reference these bounds flag 60 % of the blobs
hidden > 5 % and 0.08 % of the whole ones; the view-consistency test finds 80 % of the
first, both 88 %.
"""

from __future__ import annotations

import numpy as np

RATE = 0.05
WARMUP = 5
AREA = (0.8, 1.25)
ROUNDNESS = (0.85, 1.12)


class BlobShapes:
    """Per (camera, marker) reference area [px] and roundness of the marker's blob."""

    def __init__(self, n_cams: int, n_markers: int):
        self.area = np.full((n_cams, n_markers), np.nan)
        self.roundness = np.full((n_cams, n_markers), np.nan)
        self.count = np.zeros((n_cams, n_markers), np.int64)

    def odd(self, area: np.ndarray, roundness: np.ndarray, matched: np.ndarray) -> np.ndarray:
        """(C, n) matched views whose area or roundness (C, n) is off the reference."""
        ready = matched & (self.count >= WARMUP)
        with np.errstate(invalid="ignore", divide="ignore"):
            a, r = area / self.area, roundness / self.roundness
            off = (a < AREA[0]) | (a > AREA[1]) | (r < ROUNDNESS[0]) | (r > ROUNDNESS[1])
        return ready & off

    def update(self, area: np.ndarray, roundness: np.ndarray, accepted: np.ndarray) -> None:
        """Fold in the accepted (C, n) views' area and roundness."""
        first = accepted & (self.count == 0)
        later = accepted & (self.count > 0)
        self.area[first], self.roundness[first] = area[first], roundness[first]
        self.area[later] += RATE * (area[later] - self.area[later])
        self.roundness[later] += RATE * (roundness[later] - self.roundness[later])
        self.count[accepted] += 1

    def forget(self, markers: np.ndarray) -> None:
        """Start the markers' history again (a marker acquired anew)."""
        self.count[:, markers] = 0


def partial_views(odd: np.ndarray, matched: np.ndarray) -> np.ndarray:
    """(C, n) the odd views to leave out: all of a marker's with 3 views, when >= 2 remain
    (with 4 or more the view-consistency test chooses: there the shape test gained nothing
    on rendered harsh frames, 0.0172 -> 0.0173 mm with it)."""
    n = matched.sum(axis=0)
    left = n - odd.sum(axis=0)
    return odd & ((left >= 2) & (n <= 3))[None, :]
