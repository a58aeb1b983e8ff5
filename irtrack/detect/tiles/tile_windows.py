"""Tracking-mode detection straight from object-mode tiles, and its fallback policy.

Takes one frame set of object-mode frames (irtrack.records.frames.ObjectFrame: grid tiles of
the sensor holding LED light, one per camera), (n_cams, n_markers, 2) predicted pixels
(u, v) [px] (NaN = none) and per-camera `Levels` [DN]; gives `WindowDetections`
(irtrack.detect.windows): per camera and marker the status, centroid [px], area, peak,
roundness and flags, NaN where not FOUND. Pixels are OpenCV (u, v), centre of the
top-left pixel = (0, 0).

The full search of an object frame (irtrack.detect.tiles.tile_search, the compiled twin of
irtrack.detect.object_frame.detect_object_frame) reads every tile; once markers are
tracked, `detect_tile_windows` reads only the pixels of small windows around their
predicted positions, for all cameras and markers in one compiled call
(irtrack.detect.tiles.tile_kernel): the peak search and blob checks of
irtrack.detect.windows.detect_windows, the centroid of
irtrack.detect.centroid.centroid_windows and the imputation of unsent pixels of
detect_object_frame. So an isolated blob gets the same centroid as the full object-frame
search (tested to 1e-6 px). A blob whose windows read only sent pixels (always so with
the renderer's guard ring: the 8 neighbour tiles of every lit tile are sent) skips the
imputation rounds, which could not change it: one centroid pass, equal to the whole
frame's (tested to 1e-6 px).

`ObjectWindowTracker` adds the fallback policy of irtrack.detect.windows.WindowTracker
for object frames: full search of every camera without predictions or without levels
yet; otherwise windows, the full search of a camera in which a marker seen in the
previous set is lost or ambiguous, and a refresh of each camera every `full_frame_every`
sets, staggered (camera c at sets k with (k + c * period // n_cams) % period == 0), so no
single set pays for all cameras at once: its levels estimated again, and its tiles
scanned for opened bright pixels its windows' blobs do not explain (tens of
microseconds), which only then calls for its full search. The levels of a refreshed camera
that is not searched are first used by the next set, so their estimate (a median over the
camera's tile pixels) is left to `finish_set`, which a caller runs once the set's
result is out (the next `step` runs it first when the caller did not): the same detections,
off the set's latency. A marker a camera does not see
(out of the LED's cone, occluded) does not force a full search every set: it is looked
for again at the next periodic refresh. Every set is then the cost of its windows, bar
the few that lose a marker.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numba
import numpy as np

from irtrack.detect.levels import DetectorConfig, Levels
from irtrack.detect.object_frame import detect_object_frame, object_frame_levels
from irtrack.detect.tiles.tile_centroid import N_COLUMNS
from irtrack.detect.tiles.tile_kernel import (
    CameraLevels,
    PatchScratch,
    WindowResults,
    camera_levels,
    kernel_settings,
    tile_windows_kernel,
    tile_windows_kernel_parallel,
    unexplained_light,
    window_outputs,
)
from irtrack.detect.tiles.tile_measure import N_PRIOR_COLUMNS
from irtrack.detect.tiles.tile_search import search_object_frames
from irtrack.detect.tiles.tile_set import TileSet, tile_set
from irtrack.detect.windows import (
    AMBIGUOUS,
    FOUND,
    LOST,
    WindowDetections,
    WindowPolicy,
    window_predictions,
)
from irtrack.records.detections import FLAG_EDGE, FLAG_SATURATED, Detections
from irtrack.records.errors import ConfigError, FrameError
from irtrack.records.frames import ObjectFrame

_SCRATCH: dict[tuple[int, int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _scratch(n_cams: int, n_markers: int, size: int):
    """Reused kernel scratch: the result columns (n_cams, n_markers, N_COLUMNS) and the
    (n_cams * n_markers, size, size) float64 / bool blob patches (their contents only
    live during one call)."""
    key = (n_cams, n_markers, size)
    out = _SCRATCH.get(key)
    if out is None:
        n = n_cams * n_markers
        out = _SCRATCH[key] = (np.empty((n_cams, n_markers, N_COLUMNS)),
                               np.empty((n, size, size)), np.empty((n, size, size), bool))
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
    n_cams = len(frames)
    pred = window_predictions(predictions_uv_px, n_cams, levels, search_radius_px)
    check_threads(threads)
    if n_cams == 0:
        raise FrameError("detect_tile_windows: no frames")
    return tile_windows(tile_set(frames), pred, levels, config, search_radius_px, threads)


def tile_windows(ts: TileSet, pred: np.ndarray, levels: Sequence[Levels | None] | CameraLevels,
                 config: DetectorConfig | None = None, search_radius_px: int = 4,
                 threads: int = 1, priors: np.ndarray | None = None,
                 warm_rounds: int = 0) -> WindowDetections:
    """detect_tile_windows on a TileSet, arguments checked by the caller (a camera whose
    levels are None must have no predictions; levels may be given as the kernel's
    CameraLevels of this tile set); priors (n_cams, n_markers, 6): blob models
    (WindowDetections.models of an earlier set, NaN = none) that start the imputation of
    unsent pixels: warm_rounds + 1 centroid passes instead of impute_rounds + 1
    (tile_measure.start_models)."""
    cfg = config or DetectorConfig()
    n_cams, n_markers = pred.shape[:2]
    shape = (n_cams, n_markers)
    columns, known, unsent = _scratch(n_cams, n_markers, 2 * (cfg.window_radius_px + 2) + 1)
    results = WindowResults(columns, np.empty(shape, np.int8), np.full(shape + (2,), np.nan),
                            np.zeros(shape, bool))
    priors = (np.full((n_cams * n_markers, N_PRIOR_COLUMNS), np.nan) if priors is None
              else np.ascontiguousarray(priors, dtype=np.float64).reshape(-1, N_PRIOR_COLUMNS))
    if not isinstance(levels, CameraLevels):
        levels = camera_levels(ts, levels)
    settings = kernel_settings(cfg, search_radius_px, warm_rounds)
    if threads > 1:
        tile_windows_kernel_parallel(ts.images, ts.tile_cam, ts.origins_px, levels, pred,
                                     settings, results, PatchScratch(known, unsent), priors,
                                     int(threads))
    else:
        tile_windows_kernel(ts.images, ts.tile_cam, ts.origins_px, levels, pred, settings,
                            results, PatchScratch(known, unsent), priors)
    uv, models = np.empty(shape + (2,)), np.empty(shape + (N_PRIOR_COLUMNS,))
    area, peak, roundness = np.empty(shape), np.empty(shape), np.empty(shape)
    flags = np.empty(shape, np.uint8)
    window_outputs(columns, results.status, uv, area, peak, roundness, flags, models,
                   FLAG_SATURATED, FLAG_EDGE)
    return WindowDetections(uv, area, peak, roundness, flags, results.status, results.peak_px,
                            results.first, models)


@dataclass(frozen=True, eq=False)
class ObjectStep:
    """One frame set through ObjectWindowTracker.step.

    Attributes:
        cameras: camera names.
        windows: WindowDetections of every camera (the searched cameras' rows
            NO_PREDICTION), None when every camera was searched.
        searched: {camera index: Detections of its full search}.
    """

    cameras: tuple
    windows: WindowDetections | None
    searched: dict

    def detections(self) -> list[Detections]:
        """Per camera every blob found: its full search's, or its windows' blobs in marker
        order (a blob two windows share, once)."""
        out = []
        w = self.windows
        for c, cam in enumerate(self.cameras):
            if c in self.searched:
                out.append(self.searched[c])
                continue
            keep = np.flatnonzero(w.first[c])
            out.append(Detections(cam, w.uv_px[c, keep], w.area_px[c, keep], w.peak[c, keep],
                                  w.roundness[c, keep], w.flags[c, keep]))
        return out

    def shapes(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Per camera the (n_c,) areas [px] and roundness of `detections()`, same order."""
        w = self.windows
        areas, roundness = [], []
        for c in range(len(self.cameras)):
            if c in self.searched:
                areas.append(self.searched[c].area_px)
                roundness.append(self.searched[c].roundness)
            else:
                areas.append(w.area_px[c, w.first[c]])
                roundness.append(w.roundness[c, w.first[c]])
        return areas, roundness

    def uv_px(self) -> list[np.ndarray]:
        """Per camera the (n_c, 2) centroids [px] of `detections()`, in the same order."""
        return [self.searched[c].uv_px if c in self.searched
                else self.windows.uv_px[c, self.windows.first[c]]
                for c in range(len(self.cameras))]


@dataclass
class ObjectWindowTracker(WindowPolicy):
    """Object-frame detection with tile windows and the full-search fallback policy.

    Attributes (beyond WindowPolicy's):
        full_frame_every: period of each camera's refresh [frame sets], >= 1; default 125
            (0.5 s at 250 FPS): its levels estimated again, and its full search when its
            tiles hold light its windows do not explain (markers that reappear near their
            prediction are found by the windows anyway; the refresh is for far-off ones).
        n_refresh: refreshes so far (n_full_frame: full searches).
        pending_levels: the cameras refreshed in the last set (and not searched), whose
            levels `finish_set` estimates from that set's frames; `levels` holds theirs
            from before until then.
        threads: threads of the window kernel (detect_tile_windows; default 1).
        warm_start: a blob found by its window in the last set starts the imputation of
            its unsent pixels from its model there, moved by the change of the first moment
            of its bright pixels (all sent), in warm_rounds + 1 centroid passes instead of
            object_impute_rounds + 1, as accurate (test_tile_windows.py).
        warm_rounds: passes after the first of a warm-started blob (default 0).
        seen: (n_cams, n_markers) bool, the markers each camera found in the last set
            (after a full search: a blob within gate_px of the prediction).
        astray: cameras whose last full search found >= 3 blobs but under half of the
            predicted markers near their predictions (a knocked camera, a stale
            calibration), while most cameras agree with theirs: searched whole every set
            until they agree again, so that the tracker's camera monitor sees where their
            blobs went (none when most cameras disagree: then the predictions are off).
    """

    full_frame_every: int = 125
    threads: int = 1
    n_refresh: int = field(default=0, init=False)
    warm_start: bool = True
    warm_rounds: int = 0
    seen: np.ndarray | None = field(default=None, init=False)
    astray: set = field(default_factory=set, init=False)
    _prior: np.ndarray | None = field(default=None, init=False, repr=False)
    _levels_key: tuple | None = field(default=None, init=False, repr=False)
    _levels_arrays: tuple = field(default=(), init=False, repr=False)
    _pending: list = field(default_factory=list, init=False, repr=False)  # (c, ObjectFrame)

    def __post_init__(self):
        super().__post_init__()
        check_threads(self.threads)

    @property
    def pending_levels(self) -> tuple[int, ...]:
        return tuple(c for c, _ in self._pending)

    def finish_set(self) -> None:
        """The work of the last set whose result only the next set uses: the levels of
        the cameras it refreshed without searching them, estimated from that set's frames.
        Nothing to do when the next `step` is already under way (it calls this first)."""
        for c, frame in self._pending:
            self.levels[c] = object_frame_levels(frame, self.config)
        self._pending.clear()

    def _search(self, ts: TileSet, cameras: list[int]) -> dict[int, Detections]:
        """Full search of `cameras`, their levels estimated afresh (the compiled search
        when the tiles are whole cluster cells, else detect_object_frame)."""
        for c in cameras:
            self.levels[c] = object_frame_levels(ts.frames[c], self.config)
        self.n_full_frame += len(cameras)
        if ts.images.tile_px % self.config.cluster_cell_px:
            return {c: detect_object_frame(ts.frames[c], self.config, self.levels[c])
                    for c in cameras}
        return search_object_frames(ts, cameras, self.levels, self.config)

    def _camera_levels(self, ts: TileSet) -> CameraLevels:
        """The kernel's CameraLevels of this set: the levels' arrays rebuilt only when a
        camera's Levels changed (at its full search or refresh)."""
        if self._levels_key is None or any(
                a is not b for a, b in zip(self.levels, self._levels_key, strict=True)):
            self._levels_key = tuple(self.levels)
            self._levels_arrays = camera_levels(ts, self.levels)[1:]
        return CameraLevels(ts.fill_dn, *self._levels_arrays)

    def _unexplained(self, ts: TileSet, win: WindowDetections, c: int) -> bool:
        """Whether camera c's tiles hold opened bright pixels beyond +-window_radius_px of
        every blob its windows found (tile_kernel.unexplained_light)."""
        peaks = win.peak_px[c][win.status[c] == FOUND].astype(np.int64)
        return unexplained_light(ts.images, ts.tile_cam, ts.origins_px, ts.bounds, c,
                                 float(self.levels[c].threshold_dn), peaks,
                                 self.config.window_radius_px) > 0

    def _seen(self, c: int, pred: np.ndarray, uv: np.ndarray) -> None:
        """seen[c] <- a blob of uv (k, 2) within gate_px of each prediction (m, 2) [px]."""
        if len(uv) == 0:
            self.seen[c] = False
            return
        d = np.linalg.norm(pred[:, None, :] - uv[None, :, :], axis=2)
        self.seen[c] = np.where(np.isnan(d), np.inf, d).min(axis=1) <= self.gate_px

    def _priors(self, pred: np.ndarray) -> np.ndarray | None:
        """The last set's blob models (WindowDetections.models), None without them."""
        if not self.warm_start or self._prior is None or self._prior.shape[:2] != pred.shape[:2]:
            return None
        return self._prior

    def step(self, frames: Sequence[ObjectFrame],
             predictions_uv_px: np.ndarray | None = None) -> ObjectStep:
        """One frame set: windows and full searches by the policy; predictions (n_cams,
        n_markers, 2) [px], NaN = none, or None (full search of every camera)."""
        n = len(self.cameras)
        if len(frames) != n:
            raise FrameError(f"expected {n} object frames (cameras {self.cameras}), found"
                             f" {len(frames)}")
        self.finish_set()
        ts = tile_set(frames)
        pred = None if predictions_uv_px is None else np.asarray(predictions_uv_px, float)
        n_markers = 0 if pred is None else pred.shape[1]
        if self.seen is None or self.seen.shape != (n, n_markers):
            self.seen = np.zeros((n, n_markers), bool)
        if self.levels is None:
            self.levels = [None] * n
        k = self.n_sets
        self.n_sets += 1
        if pred is None or any(lv is None for lv in self.levels):
            self._prior = None
            self.astray.clear()
            searched = self._search(ts, list(range(n)))
            if pred is not None:
                for c in range(n):
                    self._seen(c, pred[c], searched[c].uv_px)
            return ObjectStep(tuple(self.cameras), None, searched)
        win = tile_windows(ts, pred, self._camera_levels(ts), self.config,
                           self.search_radius_px, self.threads, self._priors(pred),
                           self.warm_rounds)
        if self.warm_start:
            self._prior = win.models
        miss = self.seen & ((win.status == LOST) | (win.status == AMBIGUOUS))
        self.seen = win.status == FOUND
        search = set(np.flatnonzero(miss.any(axis=1)).tolist()) | self.astray
        # the periodic refresh, staggered over the cameras (one set never refreshes them
        # all): its full search if its tiles hold light that its windows do not explain (a
        # marker far from its prediction, a new one, a stray), which estimates its levels
        # again, or else those levels alone, for the next set (finish_set)
        period = self.full_frame_every
        for c in range(n):
            if (k + (c * period) // n) % period:
                continue
            self.n_refresh += 1
            if c not in search and self._unexplained(ts, win, c):
                search.add(c)
            if c not in search:
                self._pending.append((c, ts.frames[c]))
        search = sorted(search)
        searched = self._search(ts, search) if search else {}
        for c in search:
            self._seen(c, pred[c], searched[c].uv_px)
            predicted = int(np.isfinite(pred[c, :, 0]).sum())
            if len(searched[c].uv_px) >= 3 and 2 * int(self.seen[c].sum()) < predicted:
                self.astray.add(c)
            else:
                self.astray.discard(c)
        if 2 * len(self.astray) > n:  # most cameras off: the predictions are, not a camera
            self.astray.clear()
        return ObjectStep(tuple(self.cameras), win, searched)

    def detect(self, frames: Sequence[ObjectFrame],
               predictions_uv_px: np.ndarray | None = None) -> list[Detections]:
        """Detections per camera of one frame set (`step`'s)."""
        return self.step(frames, predictions_uv_px).detections()
