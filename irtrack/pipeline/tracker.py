"""The vision pipeline of one frame set: 2-D observations -> labeled markers -> wing shape.

    frame set (images | ObjectFrames | Detections, one per camera)
      -> detect (irtrack.pipeline.tracker_inputs: windows around the projected expectations, with
         the full search to acquire and as fallback)
      -> undistort (ideal normalised coordinates)
      -> track: project each marker's expected position, gate and claim
         observations (predictions.claim_predictions), triangulate over the claimed
         views with bad-view rejection from the expectation (triangulation.
         triangulate_from), 3-D gate against the expectation
      -> pick up: observations left over + markers missing -> correspond + assign
      -> acquire (no prior, or the wing lost): correspond everything, label by the
         wing-box triad and the nominal layout (labeling.label_acquire)
      -> Kalman update / start / gap bridging (kalman.MarkerKalman)
      -> body frame and z1..z12 (bodyframe.Baseline)

`Tracker.process` is called once per frame set (250 FPS in the closed loop); it
keeps the per-set host cost low by touching only arrays of (n_cams, n_markers), the
per-point geometry in compiled kernels (irtrack.pipeline.kernels), and builds the
per-camera Detections only when a caller asks for them. Per-stage host times are
returned with every result. Work of a set that only the next set uses (a refreshed
camera's levels) is left for `Tracker.finish_set`, which a real-time caller runs after it
has sent the set's result; `process` runs it first when the caller did not.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from irtrack.body.bodyframe import (
    Baseline,
    BodyFrame,
    check_body_frame_markers,
    fit_indices,
)
from irtrack.correspond.predictions import claim_predictions
from irtrack.correspond.search import CorrespondConfig, correspond
from irtrack.pipeline.blob_shapes import BlobShapes, partial_views
from irtrack.pipeline.frame_result import FrameResult, Uncertainty
from irtrack.pipeline.kernels import track_markers
from irtrack.pipeline.masks import masked
from irtrack.pipeline.tracker_inputs import FrameInputs
from irtrack.pipeline.view_consistency import (
    ROLE_FREE,
    ROLE_PARTIAL,
    ViewErrors,
    flagged,
    mark_roles,
)
from irtrack.records.errors import ConfigError
from irtrack.records.marker_flags import (
    MARKER_FEW_VIEWS,
    MARKER_LOST,
    MARKER_PREDICTED,
    MARKER_TWO_VIEWS,
    MARKER_VIEW_REJECTED,
)
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig, RigArrays
from irtrack.track.kalman import KalmanConfig, MarkerKalman
from irtrack.track.labeling import assign_3d, label_acquire
from irtrack.triangulate.triangulation import depths_mm, triangulate_from

STAGES = ("detect", "undistort", "match", "triangulate", "pickup", "acquire", "kalman",
          "bodyframe")


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of the tracker (defaults reproduce SPEC.md's rig and wing).

    Attributes:
        correspond: acquisition tolerances (default: from the calibration metadata).
        kalman: marker filter noise model.
        gate_px: minimum 2-D gate around a predicted marker [px].
        gate_sigma: gate growth in position standard deviations of the prediction.
        gate_mm: minimum 3-D gate between a measurement and its prediction [mm].
        pickup_gate_mm: gate of lost markers found again from their F_B position [mm].
        max_view_error_px: bad-view rejection threshold [px]; None = the correspondence's
            reproj_tol_px (from the calibration's error: a ghost 2.5 px beside a marker that
            one camera misses pulls its view's error to ~2 px, so a looser one lets it in).
        consistency_px: the view-consistency test's least threshold [px] (0 = off): a
            view whose error against the point triangulated from the other views exceeds
            max(consistency_px, consistency_scale x that camera's running median view
            error) contradicts them (a partly hidden LED, a glint merged into its blob):
            the largest subset of >= 3 views without one is kept, the marker flagged
            view_rejected (triangulate.kernels.consistent_views).
        consistency_scale: that threshold in the camera's median view errors.
        blob_shape_test: leave out a view whose blob's area or roundness is off that
            marker's recent blobs in that camera (a partly hidden LED), of a marker with 3
            views (irtrack.pipeline.blob_shapes; detections flag partial, the marker
            view_rejected).
        max_gap_frames: frame sets bridged by the prediction before a marker is lost.
        acquire_gate_mm: gate of the nominal-layout assignment at acquisition [mm].
        triad_tol_mm: tolerance on the wing-box triad distances [mm].
        refine_iterations: reweighted-DLT refinement steps.
        body_frame_fit: markers F_B is fitted to (bodyframe.FIT_MARKERS): "rigid" =
            the wing-box triad plus the modules' fixed LEDs, "triad" = the paper's three.
        object_frames: how ObjectFrame inputs are detected. "tile_windows" (default) =
            tracking windows read straight from the tiles around the projected
            expectations, one compiled call for all cameras and markers
            (irtrack.detect.tiles.tile_windows.ObjectWindowTracker), with the compiled full
            search (irtrack.detect.tiles.tile_search) to acquire, for a camera that lost a
            marker, and per camera every 125 sets: the same centroids as the full search
            for isolated blobs (benchmarks/bench_detect.py times them);
            "tiles" = every ObjectFrame searched whole (detect_object_frame) every set;
            "windows" = tiles pasted into a reused canvas and tracked like whole frames
            (no imputation of unsent rims: 3-D RMS 0.020 vs 0.014 mm on the morph wing).
        detector: settings passed to irtrack.detect (None = its defaults).
        threads: threads of the tile-window kernel (irtrack.detect.tiles.tile_windows; the same
            detections with any count) and of OpenCV's pool (cv2.setNumThreads, for the
            whole process). 1, the default, is the fastest on a loaded machine, where
            waking a worker thread takes longer than its share of work (and OpenCV's
            workers spin after it).
    """

    correspond: CorrespondConfig | None = None
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    gate_px: float = 3.0
    gate_sigma: float = 6.0
    gate_mm: float = 1.5
    pickup_gate_mm: float = 30.0
    max_view_error_px: float | None = None
    consistency_px: float = 0.12
    consistency_scale: float = 6.0
    blob_shape_test: bool = True
    max_gap_frames: int = 10
    acquire_gate_mm: float = 40.0
    triad_tol_mm: float = 3.0
    refine_iterations: int = 1
    body_frame_fit: str = "rigid"
    object_frames: str = "tile_windows"
    detector: object | None = None
    threads: int = 1

    def __post_init__(self):
        for name in ("gate_px", "gate_sigma", "gate_mm", "pickup_gate_mm", "max_view_error_px",
                     "acquire_gate_mm", "triad_tol_mm"):
            v = getattr(self, name)
            if v is None and name == "max_view_error_px":
                continue
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"TrackerConfig.{name} must be > 0, found {v!r}")
        if self.object_frames not in ("tile_windows", "windows", "tiles"):
            raise ConfigError("TrackerConfig.object_frames must be 'tile_windows', 'windows' or"
                              f" 'tiles', found {self.object_frames!r}")
        if not (np.isfinite(self.consistency_px) and self.consistency_px >= 0
                and np.isfinite(self.consistency_scale) and self.consistency_scale >= 0):
            raise ConfigError("TrackerConfig.consistency_px and consistency_scale must be >= 0,"
                              f" found {self.consistency_px!r}, {self.consistency_scale!r}")
        if self.max_gap_frames < 0:
            raise ConfigError(f"TrackerConfig.max_gap_frames must be >= 0, found"
                              f" {self.max_gap_frames}")
        if int(self.threads) != self.threads or self.threads < 1:
            raise ConfigError(f"TrackerConfig.threads must be an int >= 1, found"
                              f" {self.threads!r}")


class Tracker:
    """Frame set -> labeled markers + wing shape, with state between frame sets.

    Args:
        rig: calibrated cameras (order = the order of frame-set entries).
        layout: marker layout (scene.toml); must name the three F_B markers.
        config: TrackerConfig.
        baseline: reference shape for z_i (default: the layout's nominal shape).
        masks: irtrack.pipeline.masks.StaticMasks; observations inside them are left out.
    """

    def __init__(self, rig: Rig, layout: MarkerLayout, config: TrackerConfig | None = None,
                 baseline: Baseline | None = None, masks=None):
        check_body_frame_markers(layout)
        self.rig = rig
        self.masks = masks
        self.layout = layout
        self.config = config or TrackerConfig()
        self.correspond_config = self.config.correspond or CorrespondConfig.from_calibration(
            rig.metadata)
        self.arrays = RigArrays.from_rig(rig)
        self.max_view_error_px = (self.correspond_config.reproj_tol_px
                                  if self.config.max_view_error_px is None
                                  else self.config.max_view_error_px)
        self._fit_idx = fit_indices(layout, self.config.body_frame_fit)
        self.baseline = baseline or Baseline(layout, fit=self.config.body_frame_fit)
        n = len(layout)
        self.kalman = MarkerKalman(n, self.config.kalman)
        self.gap = np.zeros(n, np.int64)
        self.last_body_mm = self.baseline.body_mm.copy()  # last measured F_B position
        self.last_frame: BodyFrame | None = None
        self.last_time_s: float | None = None
        self.frame_index = 0
        self._px_per_mm = float(np.mean(self.arrays.focal_px)) / 2000.0
        self.inputs = FrameInputs(self.arrays.names, self.config.object_frames,
                                  self.config.detector, self.config.threads)
        self.excluded: frozenset[str] = frozenset()  # cameras whose sightings are ignored
        self.view_errors = ViewErrors(len(self.arrays), self.config.consistency_px,
                                      self.config.consistency_scale)
        self.shapes = BlobShapes(len(self.arrays), n)

    def reset(self) -> None:
        """Forget every track (next frame set acquires); excluded cameras stay excluded."""
        excluded = self.excluded
        self.__init__(self.rig, self.layout, self.config, self.baseline, self.masks)
        self.exclude_cameras(excluded)

    def exclude_cameras(self, names) -> None:
        """Ignore the sightings of these cameras (e.g. one knocked out of its calibration)
        until called again without them; their Detections still come back in FrameResult."""
        unknown = sorted(set(names) - set(self.arrays.names))
        if unknown:
            raise ConfigError(f"cannot exclude camera(s) {unknown}: not in the rig"
                              f" ({', '.join(self.arrays.names)})")
        self.excluded = frozenset(names)

    def recalibrated(self, rig: Rig) -> None:
        """Use these camera poses from the next set on (the same cameras, in order: e.g. one
        re-estimated by irtrack.track.recalibration); the tracks are kept."""
        if tuple(rig.names) != tuple(self.rig.names):
            raise ConfigError(f"recalibrated rig has cameras {rig.names}, the tracker"
                              f" {self.rig.names}")
        self.rig = rig
        self.arrays = RigArrays.from_rig(rig)

    def finish_set(self) -> None:
        """The last set's work that no result of that set depends on, only the next set
        (the levels of a tile-window refresh, tracker_inputs.FrameInputs.finish_set): for a
        caller to run once it has the set's result, off its latency. Optional: the next
        `process` runs it first, with the same results either way."""
        self.inputs.finish_set()

    def _predicted_pixels(self, expected: np.ndarray) -> np.ndarray | None:
        """(n_cams, n_markers, 2) projected expectations [px], NaN where none; None when
        no marker is expected."""
        if np.isnan(expected[:, 0]).all():
            return None
        return self.arrays.project(expected)

    # -- one frame set
    def process(self, frame_set, time_s: float | None = None) -> FrameResult:
        """Process one frame set (mapping name -> frame, or a sequence in rig order).

        Args:
            frame_set: per camera an (h, w) uint8/uint16 image, an ObjectFrame or
                Detections; None or a missing camera = nothing seen.
            time_s: timestamp [s]; default frame index / rig frame rate (250 Hz).
        """
        t_start = time.perf_counter()
        timing = dict.fromkeys(STAGES, 0.0)
        cfg = self.config
        ra = self.arrays
        n = len(self.layout)
        if time_s is None:
            time_s = self.frame_index / float(self.rig.metadata.get("frame_rate_hz", 250.0))
        if self.last_time_s is not None and self.kalman.active.any():
            self.kalman.predict(max(float(time_s) - self.last_time_s, 1e-6))
        expected, gate_mm = self._expected()
        predicted_px = self._predicted_pixels(expected)
        t, timing["kalman"] = _lap(t_start)
        seen = self.inputs.observe(frame_set, predicted_px)
        if self.masks is not None:
            seen = masked(seen, self.masks, ra.names)
        t, timing["detect"] = _lap(t)
        counts = np.array([0 if name in self.excluded else len(uv)
                           for name, uv in zip(ra.names, seen.uv_px, strict=True)], np.int64)
        pixels = np.empty((len(counts), counts.max(initial=0), 2))
        for k, uv in enumerate(seen.uv_px):
            pixels[k, : counts[k]] = uv[: counts[k]]
        obs = ra.undistort(pixels, counts)  # NaN beyond each camera's count
        t, timing["undistort"] = _lap(t)

        unlabeled = np.zeros((0, 3))
        mode = "track"
        self._role = [np.zeros(c, np.uint8) for c in counts]  # ROLE_* of each observation
        self._views = np.zeros((len(ra), n), bool)  # the views each marker was solved from
        if predicted_px is None:
            points = np.full((n, 3), np.nan)
            reproj = np.full(n, np.nan)
            n_views = np.zeros(n, np.int64)
            flags = np.zeros(n, np.uint8)
        else:
            gate_px = np.maximum(cfg.gate_px, gate_mm * self._px_per_mm)
            match = claim_predictions(ra, obs, expected, gate_px)
            shape_of = self._shape_of(seen, match) if cfg.blob_shape_test else None
            partial = (np.zeros_like(match.matched) if shape_of is None else
                       partial_views(self.shapes.odd(*shape_of, match.matched), match.matched))
            matched = match.matched & ~partial
            normalised = match.normalised
            if partial.any():  # the kernel sees a view by its coordinates
                normalised = normalised.copy()
                normalised[partial] = np.nan
            t, timing["match"] = _lap(t)
            # triangulated from the expectations, 3-D gate, flags (kernels.track_markers)
            points, reproj = np.empty((n, 3)), np.empty(n)
            n_views, flags = np.empty(n, np.int64), np.empty(n, np.uint8)
            used, err, ok = np.empty((len(ra), n), bool), np.empty((len(ra), n)), np.empty(n, bool)
            track_markers(ra.extrinsics, ra.focal_px, normalised, matched, expected,
                          gate_mm, int(cfg.refine_iterations), float(self.max_view_error_px),
                          points, reproj, n_views, flags, used, err, ok,
                          self.view_errors.thresholds_px())
            self.view_errors.watch(err, used & ok[None, :])
            self._views = used & ok[None, :]
            mark_roles(self._role, match.index, matched & ok[None, :], used)
            for k, j in zip(*np.nonzero(partial), strict=True):
                self._role[k][match.index[k, j]] = ROLE_PARTIAL
            flags[partial.any(axis=0) & ok] |= MARKER_VIEW_REJECTED
            if shape_of is not None:
                self.shapes.update(*shape_of, used & ok[None, :])
            t, timing["triangulate"] = _lap(t)
            missing = ~ok
            if missing.any():
                # observations of markers not measured go back to the pool
                taken = match.taken
                drop = match.matched & ~(ok[None, :] & used)
                taken[np.nonzero(drop)[0], match.index[drop]] = False
                free = [~taken[k, : counts[k]] for k in range(len(counts))]
                if any(f.any() for f in free):
                    unlabeled = self._pickup(obs, free, expected, gate_mm, missing, points,
                                             reproj, n_views, flags)
                    t, timing["pickup"] = _lap(t)
        known = np.isfinite(points[self._fit_idx, 0]) | self.kalman.active[self._fit_idx]
        if not known.all() and (len(self._fit_idx) <= 3 or known.sum() < 3):
            # no wing (the F_B fit's markers neither measured nor tracked): acquire
            mode = "acquire"
            unlabeled = self._acquire(obs, counts, points, reproj, n_views, flags)
            t, timing["acquire"] = _lap(t)
        measured = np.isfinite(points[:, 0])
        self._update_tracks(points, measured, flags)
        t, dt_k = _lap(t)
        timing["kalman"] += dt_k
        shape = self.baseline.shape(points)
        if shape.frame is not None:
            self.last_frame = shape.frame
            self.last_body_mm[measured] = shape.points_body_mm[measured]
        t, timing["bodyframe"] = _lap(t)
        timing["total"] = t - t_start
        self.last_time_s = float(time_s)
        result = FrameResult(self.frame_index, float(time_s), points, reproj, n_views, flags,
                             shape, unlabeled, mode, timing,
                             flagged(seen.make_detections, self._role),
                             Uncertainty(ra.extrinsics, ra.focal_px, self._views))
        self.frame_index += 1
        return result

    # -- stages
    def _shape_of(self, seen, match) -> tuple[np.ndarray, np.ndarray]:
        """(C, n) area [px] and roundness of each marker's matched blob (NaN elsewhere)."""
        area = np.full(match.matched.shape, np.nan)
        roundness = np.full(match.matched.shape, np.nan)
        for k, (a, r) in enumerate(zip(seen.area_px, seen.roundness, strict=True)):
            m = match.matched[k]
            area[k, m] = a[match.index[k, m]]
            roundness[k, m] = r[match.index[k, m]]
        return area, roundness

    def _expected(self):
        """(n, 3) expected positions and (n,) 3-D gates [mm]: the Kalman prediction for
        tracked markers, else the last F_B position carried by the last body frame."""
        cfg = self.config
        active = self.kalman.active
        if active.all():
            return self.kalman.xs[:, 0].copy(), np.maximum(
                cfg.gate_mm, cfg.gate_sigma * self.kalman.position_std_mm)
        expected = self.kalman.position_mm
        gate = np.full(len(active), np.nan)
        gate[active] = np.maximum(cfg.gate_mm, cfg.gate_sigma * self.kalman.position_std_mm[active])
        if self.last_frame is not None and not active.all():
            lost = ~active
            expected[lost] = self.last_frame.to_world(self.last_body_mm[lost])
            gate[lost] = cfg.pickup_gate_mm
        return expected, gate

    def _consistent(self, obs, found, m, c, points, reproj, n_views, flags) -> None:
        """Markers m <- the correspondence's points c solved again over their views with
        the view-consistency test (flagged view_rejected where it dropped one)."""
        tri = found.triangulation
        used = tri.used[:, c]
        nrm = np.full((len(self.arrays), len(c), 2), np.nan)
        k, j = np.nonzero(used)
        nrm[k, j] = obs[k, found.index[k, c[j]]]
        again = triangulate_from(self.arrays, nrm, tri.points_world_mm[c],
                                 iterations=int(self.config.refine_iterations),
                                 max_view_error_px=np.inf,
                                 consistency_px=self.view_errors.thresholds_px())
        mark_roles(self._role, found.index[:, c], used, again.used)
        self._views[:, m] = again.used
        points[m] = again.points_world_mm
        reproj[m] = again.reproj_px
        n_views[m] = again.n_views
        flags[m[again.n_views < tri.n_views[c]]] |= MARKER_VIEW_REJECTED

    def _pickup(self, obs, free, expected, gate_mm, missing, points, reproj, n_views, flags):
        """Correspond the observations nobody claimed; give them to missing markers.

        Gates: the tracking gate for markers still tracked (their 2-D claim failed),
        `pickup_gate_mm` for lost markers expected from F_B.
        """
        found = correspond(self.arrays, [o[: len(f)] for o, f in zip(obs, free, strict=True)],
                           self.correspond_config, available=free)
        P = found.points_world_mm
        if not len(P):
            return P
        cand = np.flatnonzero(missing & np.isfinite(expected[:, 0]))
        tracked = self.kalman.active[cand]
        gate = np.where(tracked, np.minimum(gate_mm[cand], self.config.pickup_gate_mm),
                        self.config.pickup_gate_mm)
        rows, cols = assign_3d(expected[cand], P, gate)
        m = cand[rows]
        self._consistent(obs, found, m, cols, points, reproj, n_views, flags)
        flags[m] &= ~np.uint8(MARKER_FEW_VIEWS)
        flags[m[n_views[m] == 2]] |= MARKER_TWO_VIEWS
        return np.delete(P, cols, axis=0)

    def _acquire(self, obs, counts, points, reproj, n_views, flags):
        found = correspond(self.arrays, [o[:c] for o, c in zip(obs, counts, strict=True)],
                           self.correspond_config)
        P = found.points_world_mm
        labels = label_acquire(P, self.layout, self.last_body_mm, self.config.triad_tol_mm,
                               self.config.acquire_gate_mm)
        m = np.flatnonzero(labels.found)
        c = labels.point_of_marker[m]
        points[:] = np.nan
        reproj[:] = np.nan
        flags[:] = 0
        n_views[:] = 0
        self._views[:] = False
        for role in self._role:
            role[:] = ROLE_FREE
        self.view_errors.watch(found.triangulation.view_error_px[:, c],
                                found.triangulation.used[:, c])
        self._consistent(obs, found, m, c, points, reproj, n_views, flags)
        flags[m[n_views[m] == 2]] |= MARKER_TWO_VIEWS
        self.kalman.stop(np.arange(len(points)))
        self.shapes.forget(np.arange(len(points)))
        self.gap[:] = 0
        if len(m):  # pixels per mm at the wing, for the 2-D gates
            z = depths_mm(points[m], self.arrays.extrinsics)
            self._px_per_mm = float(np.median(self.arrays.focal_px[None, :] / z))
        return np.delete(P, c, axis=0)

    def _update_tracks(self, points, measured, flags):
        kf = self.kalman
        if measured.all() and kf.active.all():  # the common case: every marker measured
            kf.update(points, measured)
            self.gap[:] = 0
            return
        upd = measured & kf.active
        kf.update(points, upd)
        new = measured & ~kf.active
        if new.any():
            kf.start(np.flatnonzero(new), points[new])
        self.gap[measured] = 0
        bridge = ~measured & kf.active
        self.gap[bridge] += 1
        lost = bridge & (self.gap > self.config.max_gap_frames)
        if lost.any():
            kf.stop(np.flatnonzero(lost))
        bridge &= ~lost
        points[bridge] = kf.x[bridge, :3]
        flags[bridge] |= MARKER_PREDICTED
        flags[~measured & ~bridge] |= MARKER_LOST


def _lap(t0: float) -> tuple[float, float]:
    t = time.perf_counter()
    return t, t - t0
