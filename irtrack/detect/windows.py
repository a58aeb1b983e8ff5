"""Tracking-mode detection: small windows around predicted pixel positions.

Takes n_cams whole grey frames ((h, w) uint8/uint16), (n_cams, n_markers, 2) predicted
pixels (u, v) [px] (NaN = none) and per-camera `Levels` [DN]; gives `WindowDetections`:
per camera and marker a status (FOUND, NO_PREDICTION, LOST, AMBIGUOUS), the centroid
[px], area [px], peak above background [DN], roundness and FLAG_* bits.

At 250 FPS a marker moves a few pixels between frames, so once markers are
acquired only small windows around their predicted positions (from the tracker, or
the last frame) need reading. `detect_windows` does that for every marker of a camera
in one compiled call (irtrack.detect.frame_kernel); `WindowTracker` adds the fallback
policy: a full-frame search (irtrack.detect.full_frame.detect_image) for a camera that
lost a marker, and periodically for new markers. A camera without a frame (None) sees nothing.

The centroid is irtrack.detect.frame_kernel's, seeded at the same peak pixel as the
full-frame search, which measures with it too: on an isolated blob both modes give the
same numbers.

Arrays: predictions and results are (n_cams, n_markers, ...) with NaN where a
camera has no prediction / did not find the marker. Pixels are OpenCV (u, v).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from irtrack.detect.frame_kernel import (  # the window statuses
    AMBIGUOUS,
    FOUND,
    LOST,
    NO_PREDICTION,
    camera_windows,
)
from irtrack.detect.full_frame import detect_image
from irtrack.detect.levels import DetectorConfig, Levels, check_image, estimate_levels
from irtrack.records.detections import Detections
from irtrack.records.errors import FrameError, ShapeError

STATUS_NAMES = {FOUND: "found", NO_PREDICTION: "no prediction", LOST: "lost",
                AMBIGUOUS: "ambiguous"}


@dataclass(frozen=True, eq=False)
class WindowDetections:
    """Result of `detect_windows` for one frame set.

    Attributes:
        uv_px: (n_cams, n_markers, 2) centroids [px], NaN unless status == FOUND.
        area_px, peak, roundness: (n_cams, n_markers) float64, NaN unless FOUND.
        flags: (n_cams, n_markers) uint8 FLAG_* bits (0 unless FOUND).
        status: (n_cams, n_markers) int8 FOUND / NO_PREDICTION / LOST / AMBIGUOUS.
        peak_px: (n_cams, n_markers, 2) float64 integer peak pixel (u, v) of the blob,
            NaN unless FOUND.
        first: (n_cams, n_markers) bool, FOUND and the first window of its peak pixel in
            the camera (None: worked out from peak_px by `to_detections`).
        models: (n_cams, n_markers, 6) the found blobs' Gaussian models (u, v [px],
            sigma [px], amplitude [DN]; irtrack.detect.tiles.tile_pixels.MODEL_*) and the first
            moment (u, v) [px] of their bright pixels (tile_kernel.PRIOR_FIRST_*), NaN
            unless FOUND; object-mode windows only (None otherwise).
    """

    uv_px: np.ndarray
    area_px: np.ndarray
    peak: np.ndarray
    roundness: np.ndarray
    flags: np.ndarray
    status: np.ndarray
    peak_px: np.ndarray
    first: np.ndarray | None = None
    models: np.ndarray | None = None

    def to_detections(self, cameras: Sequence[str]) -> list[Detections]:
        """Found blobs per camera as Detections (a blob two predictions share, once)."""
        out = []
        for c, cam in enumerate(cameras):
            if self.first is not None:
                keep = np.flatnonzero(self.first[c])
            else:
                found = np.flatnonzero(self.status[c] == FOUND)
                _, first = np.unique(self.peak_px[c, found], axis=0, return_index=True)
                keep = found[np.sort(first)]
            out.append(Detections(cam, self.uv_px[c, keep], self.area_px[c, keep],
                                  self.peak[c, keep], self.roundness[c, keep],
                                  self.flags[c, keep]))
        return out


def window_predictions(predictions_uv_px, n_cams: int, levels: Sequence,
                       search_radius_px: int) -> np.ndarray:
    """The checked inputs of a window search: predictions_uv_px as (n_cams, n_markers, 2)
    float64 [px], one levels entry per camera, a search radius >= 1 px (ShapeError if not)."""
    pred = np.asarray(predictions_uv_px, dtype=np.float64)
    if pred.ndim != 3 or pred.shape[0] != n_cams or pred.shape[2] != 2:
        raise ShapeError(f"predictions_uv_px: expected shape ({n_cams}, n_markers, 2) but"
                         f" found {pred.shape}")
    if len(levels) != n_cams:
        raise ShapeError(f"levels: expected {n_cams} (one per camera), found {len(levels)}")
    if search_radius_px < 1:
        raise ShapeError(f"search_radius_px = {search_radius_px}: expected >= 1")
    return pred


def detect_windows(images: Sequence[np.ndarray | None], predictions_uv_px: np.ndarray,
                   levels: Sequence[Levels | None], config: DetectorConfig | None = None,
                   search_radius_px: int = 4) -> WindowDetections:
    """Detect the predicted markers of every camera in small windows, in compiled code
    (irtrack.detect.frame_kernel.camera_windows, one call per camera).

    Args:
        images: n_cams (h, w) uint8/uint16 frames; None: no frame from that camera (its
            windows NO_PREDICTION, its levels may be None).
        predictions_uv_px: (n_cams, n_markers, 2) predicted pixels, NaN = none.
        levels: per camera background / threshold (e.g. from the last full frame:
            `estimate_levels`); tracking never re-estimates them.
        config: detector settings (the same as the full-frame search's).
        search_radius_px: the peak is searched within +-this of the prediction [px].
    Per window: brightest pixel of the 2 x 2-opened bright mask in the search window;
    a check window of +-(window_radius_px + 1) around it must show the whole blob
    (no opened pixel on its ring at r + 1) and the same peak; then the centroid
    (irtrack.detect.centroid's, to rounding), AMBIGUOUS when that blob is elongated
    (roundness < merge_roundness: maybe merged, the full frame decides). The tests hold
    it to a numpy twin of the same algorithm.
    """
    cfg = config or DetectorConfig()
    n_cams = len(images)
    pred = window_predictions(predictions_uv_px, n_cams, levels, search_radius_px)
    n_markers = pred.shape[1]
    shape = (n_cams, n_markers)
    status = np.empty(shape, np.int8)
    uv, peak_px = np.empty(shape + (2,)), np.empty(shape + (2,))
    area, peak_dn, roundness = np.empty(shape), np.empty(shape), np.empty(shape)
    flags, first = np.empty(shape, np.uint8), np.empty(shape, bool)
    edge_px = float(math.ceil(3.0 * cfg.window_sigma_px))
    for c, img in enumerate(images):
        if img is None:
            status[c], flags[c], first[c] = NO_PREDICTION, 0, False
            uv[c] = peak_px[c] = area[c] = peak_dn[c] = roundness[c] = np.nan
            continue
        img = check_image(img, str(c))
        lv = levels[c]
        camera_windows(img, pred[c], float(lv.background_dn), float(lv.threshold_dn),
                       float(lv.saturation_dn), int(search_radius_px), cfg.window_radius_px,
                       float(cfg.window_sigma_px), cfg.n_iterations,
                       float(cfg.merge_roundness), edge_px, status[c], uv[c], area[c],
                       peak_dn[c], roundness[c], flags[c], peak_px[c], first[c])
    return WindowDetections(uv, area, peak_dn, roundness, flags, status, peak_px, first)


# ---------------------------------------------------------------- fallback policy


@dataclass
class TrackStep:
    """One frame set through `WindowTracker.detect`.

    Attributes:
        detections: per camera, every blob found (windows + full-frame searches).
        uv_px: (n_cams, n_markers, 2) centroid assigned to each predicted marker, NaN
            where none (n_markers = 0 without predictions).
        full_frame: (n_cams,) bool, the camera ran a full-frame search this step.
        status: (n_cams, n_markers) int8 window status before the fallback.
    """

    detections: list[Detections]
    uv_px: np.ndarray
    full_frame: np.ndarray
    status: np.ndarray


@dataclass
class WindowPolicy:
    """Settings and counters shared by the tracking-window detectors (whole images:
    WindowTracker; object-mode tiles: irtrack.detect.tiles.tile_windows.ObjectWindowTracker).

    Attributes:
        cameras: camera names, in the order of the frames.
        config: detector settings.
        full_frame_every: period of the full-frame refresh [frame sets], >= 1.
        search_radius_px: window search radius [px].
        gate_px: largest prediction -> blob distance accepted after a fallback [px].
        levels: per camera, the levels of its last full search (None before).
        n_sets: frame sets detected so far; n_full_frame: full searches run so far.
    """

    cameras: list[str]
    config: DetectorConfig = field(default_factory=DetectorConfig)
    full_frame_every: int = 50
    search_radius_px: int = 4
    gate_px: float = 4.0
    levels: list[Levels] | None = field(default=None, init=False)
    n_sets: int = field(default=0, init=False)
    n_full_frame: int = field(default=0, init=False)

    def __post_init__(self):
        if int(self.full_frame_every) != self.full_frame_every or self.full_frame_every < 1:
            raise ShapeError(f"full_frame_every = {self.full_frame_every!r}: expected an int"
                             " >= 1")


@dataclass
class WindowTracker(WindowPolicy):
    """Detection with tracking windows and the full-frame fallback policy.

    Policy per frame set: every camera runs a full-frame search when there are no
    predictions or no levels yet; otherwise windows around the predictions, and a
    full-frame search of a camera in which a predicted marker was lost or ambiguous, and
    of each camera once every `full_frame_every` sets (to pick up new markers; staggered
    over the cameras, so that one set never refreshes them all: a set's cost stays near
    its windows'). After a full search the predicted markers are matched to its blobs
    within `gate_px`. Levels (background, threshold) are re-estimated at each full-frame
    search. Attributes: WindowPolicy's.
    """

    def _full(self, c: int, image) -> Detections:
        self.levels[c] = estimate_levels(image, self.config, self.cameras[c])
        self.n_full_frame += 1
        return detect_image(image, self.cameras[c], self.config, self.levels[c])

    def detect(self, images: Sequence[np.ndarray | None],
               predictions_uv_px: np.ndarray | None = None) -> TrackStep:
        """Detect one frame set; predictions (n_cams, n_markers, 2) or None. An image None:
        nothing from that camera this set (no blobs, no search, its levels kept)."""
        n = len(self.cameras)
        if len(images) != n:
            raise FrameError(f"expected {n} images (cameras {self.cameras}), found"
                             f" {len(images)}")
        k = self.n_sets
        self.n_sets += 1
        if self.levels is None:
            self.levels = [None] * n
        n_markers = 0 if predictions_uv_px is None else np.asarray(predictions_uv_px).shape[1]
        here = [img is not None for img in images]
        if predictions_uv_px is None or any(self.levels[c] is None for c in range(n) if here[c]):
            dets = [self._full(c, img) if here[c] else Detections.empty(self.cameras[c])
                    for c, img in enumerate(images)]
            uv = np.full((n, n_markers, 2), np.nan)
            if predictions_uv_px is not None:
                for c in range(n):
                    uv[c] = assign(np.asarray(predictions_uv_px[c], float), dets[c].uv_px,
                                   self.gate_px)
            return TrackStep(dets, uv, np.array(here, bool),
                             np.full((n, n_markers), NO_PREDICTION, np.int8))
        win = detect_windows(images, predictions_uv_px, self.levels, self.config,
                             self.search_radius_px)
        dets = win.to_detections(self.cameras)
        uv = win.uv_px.copy()
        full = np.zeros(n, bool)
        period = self.full_frame_every
        for c in np.flatnonzero(here):
            due = (k + (c * period) // n) % period == 0  # this camera's periodic refresh
            if due or np.any((win.status[c] == LOST) | (win.status[c] == AMBIGUOUS)):
                full[c] = True
                dets[c] = self._full(c, images[c])
                uv[c] = assign(np.asarray(predictions_uv_px[c], float), dets[c].uv_px,
                               self.gate_px)
        return TrackStep(dets, uv, full, win.status)


def assign(pred: np.ndarray, uv: np.ndarray, gate_px: float) -> np.ndarray:
    """Greedy nearest-first matching of (m, 2) predictions to (k, 2) blobs [px] -> (m, 2)
    the blob of each prediction, NaN where none lies within gate_px [px] (each blob once)."""
    out = np.full(pred.shape, np.nan)
    if len(uv) == 0 or len(pred) == 0:
        return out
    d = np.linalg.norm(pred[:, None, :] - uv[None, :, :], axis=2)
    d[~np.isfinite(d)] = np.inf
    rows, cols = set(), set()
    for flat in np.argsort(d, axis=None):
        i, j = divmod(int(flat), d.shape[1])
        if d[i, j] > gate_px:
            break
        if i in rows or j in cols:
            continue
        out[i] = uv[j]
        rows.add(i)
        cols.add(j)
    return out
