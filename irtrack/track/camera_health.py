"""Per-camera calibration health from reprojection residuals: is a camera still where its
calibration says it is?

A camera knocked after its calibration (a bumped camera) still sees the markers, but every one
of them lands away from where the calibration projects it, while the other cameras agree with
each other. ``CameraHealth.update(result)`` takes the tracker's FrameResult of each frame set:
it projects the labeled markers measured in that set into each camera (the calibration's
``Camera.project``) and takes, per camera, the median over those markers of the distance from
each projection to the nearest detection of that camera (px; a marker with no detection within
``match_px`` is not counted). The running statistic of a camera is the median of its per-set
residuals over the last ``window_s`` seconds; a camera whose running statistic exceeds
``threshold_px`` over at least ``min_sets`` sets is reported as moved (a ``CameraEvent``) and
stays so until ``recalibrated(name)``. Ghosts, occlusions and dead LEDs barely move a median
over the markers; a dark camera has no residual (no detections) and is never reported moved.

Arrays: pixels (u, v) = (column, row); NaN = not measured.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from irtrack.records.errors import ConfigError
from irtrack.records.rig import Rig


@dataclass(frozen=True)
class CameraEvent:
    """A camera found out of its calibration: at time_s [s] (the frame set's time), its
    running median residual residual_px [px] over the window."""

    camera: str
    time_s: float
    residual_px: float
    kind: str = "moved"

    def as_dict(self) -> dict:
        return {"camera": self.camera, "kind": self.kind, "time_s": self.time_s,
                "residual_px": self.residual_px}

    @property
    def message(self) -> str:
        return (f"camera {self.camera} moved since its calibration: its detections lie a median"
                f" {self.residual_px:.2f} px from the markers' projections (t = {self.time_s:.3f}"
                " s); its sightings are dropped until it is recalibrated")


def nearest_distance_px(projected_px: np.ndarray, detected_px: np.ndarray) -> np.ndarray:
    """(n,) distance [px] from each projection (n, 2) to the nearest detection (m, 2); inf
    when there is no detection, NaN for a NaN projection."""
    if not len(detected_px):
        return np.where(np.isnan(projected_px[:, 0]), np.nan, np.inf)
    d = projected_px[:, None, :] - detected_px[None, :, :]
    return np.sqrt(np.min(d[..., 0] ** 2 + d[..., 1] ** 2, axis=1))


def set_residuals_px(rig: Rig, points_world_mm: np.ndarray, detections: list,
                     match_px: float, min_markers: int) -> np.ndarray:
    """(n_cams,) median distance [px] from the projections of the markers (k, 3) to each
    camera's nearest detection (only those within match_px count); NaN for a camera with fewer
    than min_markers such markers."""
    out = np.full(len(rig), np.nan)
    for k, (cam, det) in enumerate(zip(rig, detections, strict=True)):
        if len(det) == 0 or len(points_world_mm) < min_markers:
            continue
        uv = cam.project(points_world_mm)
        inside = cam.in_image(uv)
        dist = nearest_distance_px(uv[inside], det.uv_px)
        dist = dist[dist <= match_px]
        if len(dist) >= min_markers:
            out[k] = float(np.median(dist))
    return out


class CameraHealth:
    """Running reprojection residual of every camera of a rig; reports a moved camera.

    Args:
        rig: the calibration the tracker uses.
        threshold_px: running median residual above which a camera has moved [px] (a rig
            calibrated to a few hundredths of a pixel sits far below 1 px).
        window_s: length of the running window [s].
        min_sets: frame sets with a residual the window needs before a camera is judged.
        match_px: a marker whose projection has no detection this close is not counted [px].
        min_markers: markers a frame set needs in a camera for a residual.
    """

    def __init__(self, rig: Rig, threshold_px: float = 1.0, window_s: float = 0.2,
                 min_sets: int = 5, match_px: float = 50.0, min_markers: int = 4):
        for name, v in (("threshold_px", threshold_px), ("window_s", window_s),
                        ("match_px", match_px)):
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"CameraHealth.{name} must be > 0, found {v!r}")
        if min_sets < 1 or min_markers < 1:
            raise ConfigError(f"CameraHealth: min_sets and min_markers must be >= 1, found"
                              f" {min_sets}, {min_markers}")
        self.rig = rig
        self.threshold_px, self.window_s = float(threshold_px), float(window_s)
        self.min_sets, self.match_px, self.min_markers = int(min_sets), float(match_px), \
            int(min_markers)
        self._history: dict[str, deque] = {name: deque() for name in rig.names}
        self.moved: dict[str, CameraEvent] = {}  # camera -> the event that reported it
        self.events: list[CameraEvent] = []

    def running_residual_px(self, name: str) -> float:
        """The camera's median per-set residual over the window [px]; NaN without data."""
        values = [r for _, r in self._history[name]]
        return float(np.median(values)) if values else float("nan")

    def update(self, result, detections: list | None = None) -> list[CameraEvent]:
        """Take one frame set's pipeline.FrameResult; return the cameras newly found moved.
        detections: per camera, in place of result.detections (e.g. a full search of a camera
        whose tracking windows came back empty although it sent light)."""
        measured = result.measured
        points = result.points_world_mm[measured]
        residuals = set_residuals_px(self.rig, points, detections or result.detections,
                                     self.match_px, self.min_markers)
        t = float(result.time_s)
        new = []
        for name, r in zip(self.rig.names, residuals, strict=True):
            history = self._history[name]
            if np.isfinite(r):
                history.append((t, float(r)))
            while history and history[0][0] < t - self.window_s:
                history.popleft()
            if name in self.moved or len(history) < self.min_sets:
                continue
            running = self.running_residual_px(name)
            if running > self.threshold_px:
                event = CameraEvent(name, t, running)
                self.moved[name] = event
                self.events.append(event)
                new.append(event)
        return new

    def recalibrated(self, name: str) -> None:
        """The camera has a new calibration: forget its history and its moved state."""
        if name not in self._history:
            raise ConfigError(f"no camera {name!r} in the rig ({', '.join(self.rig.names)})")
        self.moved.pop(name, None)
        self._history[name].clear()
