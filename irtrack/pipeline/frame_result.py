"""The output of one frame set of the Tracker (irtrack.pipeline.tracker): labeled markers,
their flags and uncertainties, the wing shape."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from irtrack.body.bodyframe import BodyFrame, WingShape
from irtrack.records.marker_flags import MARKER_PREDICTED
from irtrack.triangulate.uncertainty import point_covariances, pooled_sigma_px


@dataclass(eq=False)
class Uncertainty:
    """What a FrameResult's position covariances are computed from."""

    extrinsics: np.ndarray  # (C, 3, 4) of the rig the set was solved with
    focal_px: np.ndarray  # (C,)
    views: np.ndarray  # (C, n_markers) bool, the views each marker was solved from
    cov: np.ndarray | None = None  # (n_markers, 3, 3), made on first access


@dataclass(frozen=True, eq=False)
class FrameResult:
    """Output of one frame set.

    Attributes:
        frame: frame-set index.
        time_s: timestamp [s].
        points_world_mm: (n_markers, 3) labeled positions in F_C [mm], NaN if unknown.
        reproj_px: (n_markers,) RMS reprojection error [px], NaN if not measured.
        n_views: (n_markers,) int, cameras used (or available, when < 2).
        flags: (n_markers,) uint8 irtrack.records.marker_flags.MARKER_* bits.
        shape: wing shape (z1..z12, markers in F_B, body frame).
        unlabeled_world_mm: (k, 3) 3-D points no marker claimed (ghosts, strays).
        mode: "acquire" or "track".
        timing_s: host time per stage (STAGES) and "total" [s].
        detections_of: per-camera Detections used, or a callable that makes them
            (`detections` builds them on first access: most sets are never asked).
        uncertainty_of: what `position_cov_mm2` is computed from (on first access).
    """

    frame: int
    time_s: float
    points_world_mm: np.ndarray
    reproj_px: np.ndarray
    n_views: np.ndarray
    flags: np.ndarray
    shape: WingShape
    unlabeled_world_mm: np.ndarray
    mode: str
    timing_s: dict
    detections_of: list | Callable[[], list] = field(repr=False)
    uncertainty_of: Uncertainty | None = field(default=None, repr=False)

    @property
    def detections(self) -> list:
        """Per-camera Detections used."""
        if callable(self.detections_of):
            object.__setattr__(self, "detections_of", self.detections_of())
        return self.detections_of

    @property
    def sigma_px(self) -> float:
        """Per-axis pixel noise of this set's views [px], pooled from the markers' residuals
        (irtrack.triangulate.uncertainty.pooled_sigma_px); NaN without 2-view markers."""
        return pooled_sigma_px(self.reproj_px, self.n_views)

    @property
    def position_cov_mm2(self) -> np.ndarray:
        """(n_markers, 3, 3) covariance of each measured marker's position [mm^2] from its
        views and `sigma_px` (irtrack.triangulate.uncertainty); NaN where not measured."""
        u = self.uncertainty_of
        if u is None:
            return np.full((len(self.points_world_mm), 3, 3), np.nan)
        if u.cov is None:
            cov = point_covariances(u.extrinsics, u.focal_px, self.points_world_mm, u.views,
                                    self.sigma_px)
            cov[~self.measured] = np.nan
            object.__setattr__(u, "cov", cov)
        return u.cov

    @property
    def position_std_mm(self) -> np.ndarray:
        """(n_markers, 3) standard deviations of x, y, z [mm]; NaN where not measured."""
        return np.sqrt(np.diagonal(self.position_cov_mm2, axis1=1, axis2=2))

    @property
    def z_mm(self) -> np.ndarray:
        return self.shape.z_mm

    @property
    def body_frame(self) -> BodyFrame | None:
        return self.shape.frame

    @property
    def measured(self) -> np.ndarray:
        """(n_markers,) bool, triangulated this frame set (not bridged)."""
        return np.isfinite(self.points_world_mm[:, 0]) & ~(self.flags & MARKER_PREDICTED > 0)
