"""2-D LED observations of one camera in one frame, the hand-off from
segmentation to reconstruction.

Pixels are OpenCV (u, v) = (column, row), centre of the top-left pixel at
(0, 0). Scikit-image style (row, col) never crosses this boundary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irtrack.records.errors import ShapeError

# Bit flags per blob (uint8).
FLAG_SATURATED = 1  # at least one pixel at the sensor's maximum value
FLAG_MERGED = 2  # the blob holds more than one LED
FLAG_EDGE = 4  # touches the image border: centroid may be biased
FLAG_SPLIT = 8  # one of the observations split out of a merged blob
# set by the tracker (irtrack.pipeline.tracker) on the Detections of its results
FLAG_INCONSISTENT = 16  # a marker's view the n-view solve dropped (the other views disagree)
FLAG_UNCLAIMED = 32  # no marker took it (a reflection, glint, lamp, hot pixel, stray)
FLAG_PARTIAL = 64  # its area or roundness is off the marker's recent blobs: left out
FLAG_NAMES = {FLAG_SATURATED: "saturated", FLAG_MERGED: "merged", FLAG_EDGE: "edge",
              FLAG_SPLIT: "split", FLAG_INCONSISTENT: "inconsistent",
              FLAG_UNCLAIMED: "unclaimed", FLAG_PARTIAL: "partial"}


@dataclass(frozen=True, eq=False)
class Detections:
    """Blobs found in one image.

    Attributes:
        camera: camera name.
        uv_px: (n, 2) float64 subpixel centroids (u, v) [px].
        area_px: (n,) float64 blob area [px].
        peak: (n,) float64 peak grey level above background [DN].
        roundness: (n,) float64 minor/major axis ratio of the blob, 1 = round.
        flags: (n,) uint8 FLAG_* bits.
    """

    camera: str
    uv_px: np.ndarray
    area_px: np.ndarray
    peak: np.ndarray
    roundness: np.ndarray
    flags: np.ndarray

    def __post_init__(self):
        uv = np.asarray(self.uv_px, dtype=np.float64).reshape(-1, 2)
        n = len(uv)
        object.__setattr__(self, "uv_px", uv)
        for name, dtype in (("area_px", np.float64), ("peak", np.float64),
                            ("roundness", np.float64), ("flags", np.uint8)):
            value = np.asarray(getattr(self, name), dtype=dtype).reshape(-1)
            if len(value) != n:
                raise ShapeError(f"Detections.{name}: expected shape ({n},), found {value.shape}")
            object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return len(self.uv_px)

    @staticmethod
    def empty(camera: str) -> Detections:
        z = np.zeros(0)
        return Detections(camera, np.zeros((0, 2)), z, z, z, np.zeros(0, np.uint8))

    def select(self, mask: np.ndarray) -> Detections:
        return Detections(self.camera, self.uv_px[mask], self.area_px[mask], self.peak[mask],
                          self.roundness[mask], self.flags[mask])
