"""Tracking-mode detection straight from object-mode tiles, and its fallback policy.

Takes one frame set of object-mode frames (irtrack.frames.ObjectFrame: grid tiles of
the sensor holding LED light, one per camera), (n_cams, n_markers, 2) predicted pixels
(u, v) [px] (NaN = none) and per-camera `Levels` [DN]; gives `WindowDetections`
(irtrack.detect.windows): per camera and marker the status, centroid [px], area, peak,
roundness and flags, NaN where not FOUND. Pixels are OpenCV (u, v), centre of the
top-left pixel = (0, 0).

The full search of an object frame (irtrack.detect.object_frame.detect_object_frame)
reads every tile; once markers are tracked, `detect_tile_windows` reads only the pixels
of small windows around their predicted positions, for all cameras and markers in one
compiled call (irtrack.detect.tile_kernel): the peak search and blob checks of
irtrack.detect.windows.detect_windows, the centroid of
irtrack.detect.centroid.centroid_windows and the imputation of unsent pixels of
detect_object_frame. So an isolated blob gets the same centroid as the full object-frame
search (tested to 1e-6 px). A blob whose windows read only sent pixels (always so with
the renderer's guard ring: the 8 neighbour tiles of every lit tile are sent) skips the
imputation rounds, which could not change it: one centroid pass, equal to the whole
frame's (tested to 1e-6 px).

`ObjectWindowTracker` adds the fallback policy of irtrack.detect.windows.WindowTracker
for object frames: full search (detect_object_frame) of every camera without
predictions or without levels yet; otherwise windows, the full search of a camera in
which a marker seen in the previous set is lost or ambiguous, and of each camera every
`full_frame_every` sets, staggered (camera c at sets k with (k + c * period // n_cams)
% period == 0), so no single set pays for all cameras at once.
A marker a camera does not see (out of the LED's cone, occluded) does not force a full
search every set: it is looked for again at the next periodic refresh.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numba
import numpy as np

from irtrack.detect.levels import DetectorConfig, Levels
from irtrack.detect.object_frame import detect_object_frame, object_frame_levels
from irtrack.detect.tile_centroid import (
    COL_AREA,
    COL_EDGE,
    COL_PEAK,
    COL_ROUNDNESS,
    COL_SATURATED,
    COL_U,
    COL_V,
    N_COLUMNS,
)
from irtrack.detect.tile_kernel import (
    CameraLevels,
    KernelSettings,
    PatchScratch,
    WindowResults,
    tile_windows_kernel,
)
from irtrack.detect.tile_pixels import TileImages
from irtrack.detect.windows import (
    AMBIGUOUS,
    FOUND,
    LOST,
    WindowDetections,
    WindowPolicy,
    assign,
)
from irtrack.detections import FLAG_EDGE, FLAG_SATURATED, Detections
from irtrack.errors import ConfigError, FrameError, ShapeError
from irtrack.frames import ObjectFrame


@dataclass
class _Scratch:
    """The per-rig tile lookup grid, reused between frame sets (all -1 between calls)."""

    lut: np.ndarray


_SCRATCH: dict[tuple, _Scratch] = {}


def _lut(n_cams: int, grid_h: int, grid_w: int) -> np.ndarray:
    key = (n_cams, grid_h, grid_w)
    scratch = _SCRATCH.get(key)
    if scratch is None:
        scratch = _SCRATCH[key] = _Scratch(np.full(key, -1, np.int32))
    return scratch.lut


_PATCHES: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _patches(n: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Reused (n, size, size) float64 / bool scratch of the blob patches."""
    key = (n, size)
    out = _PATCHES.get(key)
    if out is None:
        out = _PATCHES[key] = (np.empty((n, size, size)), np.empty((n, size, size), bool))
    return out


def check_threads(threads: int) -> None:
    """ConfigError unless 1 <= threads <= numba's thread pool (NUMBA_NUM_THREADS)."""
    if int(threads) != threads or not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
        raise ConfigError(f"threads = {threads!r}: expected an int from 1 to"
                          f" {numba.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS)")


def detect_tile_windows(frames: Sequence[ObjectFrame], predictions_uv_px: np.ndarray,
                        levels: Sequence[Levels], config: DetectorConfig | None = None,
                        search_radius_px: int = 4, threads: int = 1) -> WindowDetections:
    """Detect the predicted markers of every camera in windows read from the tiles.

    Args:
        frames: n_cams ObjectFrames of one frame set (one tile size and dtype).
        predictions_uv_px: (n_cams, n_markers, 2) predicted pixels, NaN = none.
        levels: per camera background / threshold / saturation [DN] (e.g. from the last
            full search: `object_frame_levels`); never re-estimated here.
        config: detector settings (the full search's).
        search_radius_px: the peak is searched within +-this of the prediction [px].
        threads: 1 = one thread (the default); n > 1 = the windows and blobs split over n
            threads (numba prange), with the same results. Worker threads that slept
            between frame sets must be woken, which on a loaded machine can take longer
            than the work itself (benchmarks/bench_detect.py measures both).
    Returns the WindowDetections of irtrack.detect.windows.detect_windows (same statuses);
    the centroid of a found blob equals detect_object_frame's for an isolated blob.
    """
    cfg = config or DetectorConfig()
    n_cams = len(frames)
    pred = np.asarray(predictions_uv_px, dtype=np.float64)
    if pred.ndim != 3 or pred.shape[0] != n_cams or pred.shape[2] != 2:
        raise ShapeError(f"predictions_uv_px: expected shape ({n_cams}, n_markers, 2) but"
                         f" found {pred.shape}")
    if len(levels) != n_cams:
        raise ShapeError(f"levels: expected {n_cams} (one per camera), found {len(levels)}")
    if search_radius_px < 1:
        raise ShapeError(f"search_radius_px = {search_radius_px}: expected >= 1")
    check_threads(threads)
    if n_cams == 0:
        raise FrameError("detect_tile_windows: no frames")
    t = frames[0].tile_px
    dtype = frames[0].tiles.dtype
    for fr in frames:
        if not isinstance(fr, ObjectFrame):
            raise FrameError(f"expected ObjectFrames, found {type(fr).__name__}")
        if fr.tile_px != t or fr.tiles.dtype != dtype or dtype not in (np.uint8, np.uint16):
            raise FrameError(f"object frame '{fr.camera}': tiles {fr.tile_px} px {fr.tiles.dtype},"
                             f" expected {t} px uint8/uint16 like '{frames[0].camera}'")
    sizes = np.array([fr.size_px for fr in frames], dtype=np.int64)
    counts = [len(fr.tiles) for fr in frames]
    tiles = np.concatenate([fr.tiles for fr in frames]) if sum(counts) else np.zeros(
        (0, t, t), dtype)
    origins = (np.concatenate([fr.origins_px for fr in frames]).astype(np.int64)
               if sum(counts) else np.zeros((0, 2), np.int64))
    tile_cam = np.repeat(np.arange(n_cams), counts)
    lut = _lut(n_cams, int(-(-sizes[:, 1].max() // t)), int(-(-sizes[:, 0].max() // t)))
    images = TileImages(tiles, lut, t, sizes)
    cam_levels = CameraLevels(
        np.array([round(fr.background_dn) for fr in frames], dtype=np.float64),
        np.array([lv.background_dn for lv in levels], dtype=np.float64),
        np.array([lv.threshold_dn for lv in levels], dtype=np.float64),
        np.array([lv.saturation_dn for lv in levels], dtype=np.float64))
    settings = KernelSettings(int(search_radius_px), cfg.window_radius_px,
                              float(cfg.window_sigma_px), cfg.n_iterations,
                              float(cfg.merge_roundness), cfg.object_impute_rounds,
                              3.0 * cfg.window_sigma_px)
    n_markers = pred.shape[1]
    results = WindowResults(np.full((n_cams, n_markers, N_COLUMNS), np.nan),
                            np.empty((n_cams, n_markers), np.int8),
                            np.full((n_cams, n_markers, 2), np.nan),
                            np.zeros((n_cams, n_markers), bool))
    patches = PatchScratch(*_patches(n_cams * n_markers, 2 * (cfg.window_radius_px + 2) + 1))
    tile_windows_kernel(images, tile_cam, origins, cam_levels, pred, settings, results, patches,
                        int(threads))
    col = results.columns
    found = results.status == FOUND
    nan = np.where(found, 1.0, np.nan)
    uv = col[:, :, COL_U:COL_V + 1] * nan[:, :, None]
    flags = np.where(found, np.where(col[:, :, COL_SATURATED] > 0, FLAG_SATURATED, 0)
                     | np.where(col[:, :, COL_EDGE] > 0, FLAG_EDGE, 0), 0).astype(np.uint8)
    return WindowDetections(uv, col[:, :, COL_AREA] * nan, col[:, :, COL_PEAK] * nan,
                            col[:, :, COL_ROUNDNESS] * nan, flags, results.status,
                            results.peak_px, results.first)


@dataclass
class ObjectWindowTracker(WindowPolicy):
    """Object-frame detection with tile windows and the full-search fallback policy.

    Attributes (beyond WindowPolicy's):
        full_frame_every: period of the full search of every camera [frame sets], >= 1;
            default 125 (0.5 s at 250 FPS): one full search per camera and period, a
            small share of the windows' cost (benchmarks/bench_detect.py); markers that
            reappear near their prediction are found by the windows anyway, the refresh
            is for far-off ones and the levels.
        seen: (n_cams, n_markers) bool, markers each camera found in the last set.
    """

    full_frame_every: int = 125
    seen: np.ndarray | None = field(default=None, init=False)

    def _full(self, c: int, frame: ObjectFrame) -> Detections:
        self.levels[c] = object_frame_levels(frame, self.config)
        self.n_full_frame += 1
        return detect_object_frame(frame, self.config, self.levels[c])

    def detect(self, frames: Sequence[ObjectFrame],
               predictions_uv_px: np.ndarray | None = None) -> list[Detections]:
        """Detections per camera of one frame set; predictions (n_cams, n_markers, 2) or
        None (full search of every camera)."""
        n = len(self.cameras)
        if len(frames) != n:
            raise FrameError(f"expected {n} object frames (cameras {self.cameras}), found"
                             f" {len(frames)}")
        n_markers = 0 if predictions_uv_px is None else np.asarray(predictions_uv_px).shape[1]
        if self.seen is None or self.seen.shape != (n, n_markers):
            self.seen = np.zeros((n, n_markers), bool)
        if self.levels is None:
            self.levels = [None] * n
        k = self.n_sets
        self.n_sets += 1
        if predictions_uv_px is None or any(lv is None for lv in self.levels):
            dets = [self._full(c, fr) for c, fr in enumerate(frames)]
            for c in range(n):
                if n_markers:
                    uv = assign(np.asarray(predictions_uv_px[c], float), dets[c].uv_px,
                                 self.gate_px)
                    self.seen[c] = np.isfinite(uv[:, 0])
            return dets
        win = detect_tile_windows(frames, predictions_uv_px, self.levels, self.config,
                                  self.search_radius_px)
        dets = win.to_detections(self.cameras)
        miss = self.seen & ((win.status == LOST) | (win.status == AMBIGUOUS))
        self.seen = win.status == FOUND
        # periodic refresh, staggered over the cameras (one set never searches them all)
        period = self.full_frame_every
        due = (k + (np.arange(n) * period) // n) % period == 0
        for c in np.flatnonzero(miss.any(axis=1) | due):
            dets[c] = self._full(c, frames[c])
            uv = assign(np.asarray(predictions_uv_px[c], float), dets[c].uv_px, self.gate_px)
            self.seen[c] = np.isfinite(uv[:, 0])
        return dets
