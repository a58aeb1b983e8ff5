"""Frame sets -> unlabeled 3-D points, the way irtrack-track's acquisition finds them.

    frame set (images | ObjectFrames | Detections, one per camera)
      -> detect (irtrack.pipeline.tracker_inputs.FrameInputs, no prediction: the full search)
      -> undistort (irtrack.records.rig.RigArrays)
      -> correspond + triangulate (irtrack.correspond.search.correspond), points seen by only two
         cameras included (a body's marker often is, behind another body)

The points carry no label; irtrack.bodies.track finds the bodies among them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irtrack.correspond.search import CorrespondConfig, correspond
from irtrack.pipeline.tracker_inputs import FrameInputs
from irtrack.records.rig import Rig, RigArrays


@dataclass(frozen=True, eq=False)
class SetPoints:
    """The unlabeled points of one frame set.

    Attributes:
        points_world_mm: (m, 3) [mm]; reproj_px: (m,) RMS reprojection error [px];
        n_views: (m,) cameras used; make_detections: builds the per-camera Detections.
    """

    points_world_mm: np.ndarray
    reproj_px: np.ndarray
    n_views: np.ndarray
    make_detections: object


class PointFinder:
    """Unlabeled 3-D points of a calibrated rig's frame sets.

    Args:
        rig: the cameras, in the order of the frame sets' entries.
        config: correspondence tolerances (default: from the calibration, two-view points
            allowed).
    """

    def __init__(self, rig: Rig, config: CorrespondConfig | None = None):
        self.arrays = RigArrays.from_rig(rig)
        self.config = config or CorrespondConfig.from_calibration(rig.metadata,
                                                                  allow_two_view=True)
        self.inputs = FrameInputs(self.arrays.names)

    def find(self, frame_set) -> SetPoints:
        """One frame set (mapping camera name -> frame, or a sequence in rig order)."""
        seen = self.inputs.observe(frame_set, None)
        counts = np.array([len(uv) for uv in seen.uv_px], np.int64)
        pixels = np.full((len(counts), counts.max(initial=0), 2), np.nan)
        for k, uv in enumerate(seen.uv_px):
            pixels[k, : counts[k]] = uv
        obs = self.arrays.undistort(pixels, counts)
        found = correspond(self.arrays, [o[:c] for o, c in zip(obs, counts, strict=True)],
                           self.config)
        tri = found.triangulation
        return SetPoints(tri.points_world_mm, tri.reproj_px, tri.n_views, seen.make_detections)
