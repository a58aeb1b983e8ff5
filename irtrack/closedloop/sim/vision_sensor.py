"""The vision pipeline as the closed loop's sensor: plant z -> LEDs -> five cameras
-> detection -> reconstruction -> z in F_B.

``VisionSensor.observe(frame, t_mid_s, z_true_mm (12,) mm)`` gives a loop.SensorSample:
the measured z (12,) mm in F_B (NaN where a station is not seen) and the time from the
exposure midpoint until it is on the host, s. It also keeps per-frame figures (measured
host and render times, modelled processing, in s; labeled fraction; mean reprojection
error in px).

Per camera frame (250 FPS):
  1. LED positions from the plant's true z[12] and the wing's rigid motion
     (synthetic_data.wing) at the exposure midpoint, on the wing as built (`scene_layout`:
     the LEDs glued within a placement error of the nominal layout);
  2. the renderer draws every camera's frame (object mode by default: only the
     tiles with LED light; `render="grayscale"` draws whole frames);
  3. irtrack.pipeline.tracker.Tracker detects, corresponds, triangulates, labels and
     fits F_B, with the rig from the calibration and the nominal layout, against the
     baseline captured from a recording of the unmorphed wing before the run;
  4. the sample is available after: half the exposure + camera transfer + host
     processing drawn from the seeded latency model (`LatencyModel`; the measured host
     time only with `LatencyModel.measured()`, which is not reproducible).
The z reported is that of the markers measured in the frame set (one the tracker only
bridged by its prediction is reported as not measured).
Simulated time never reads the host's clock unless asked to: the host times are measured
and reported beside the modelled ones. The host time of a set (`host_s`; the CPU time of
the thread in it: `host_cpu_s`) spans the images to z, no more, no less
(`VisionSensor._measure`): detection, correspondence, triangulation, labeling, the Kalman
filters, the body frame and z; not the rendering, the tracker's work for the next set
(`Tracker.finish_set`), the figures, the recording or the camera monitor. In that span the
thread runs at real-time priority where the system allows it (SpanPriority: SCHED_FIFO 1),
the collector off: the spikes of a loaded machine were other processes' time slices landing
in it.

A camera can be darkened from a given time on (`dark_cameras`), to show that the
loop keeps running on the cameras that remain. Faults (faults.FaultSchedule) are applied where
they happen: LEDs hidden or dead before rendering, a bumped camera rendered turned (the tracker
keeps the old calibration), dark or dropped frames and reflections on the rendered frames, a
processing spike in the latency model. A CameraHealth monitor (irtrack.track.camera_health) watches
every camera's reprojection residuals; a camera found out of its calibration is reported
(`camera_events`, the recording's events) and its sightings dropped by the tracker.
"""

from __future__ import annotations

import gc
import logging
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from irtrack.body.bodyframe import Baseline
from irtrack.closedloop.sim.fault_frames import (
    add_reflections,
    blank,
    reflections_beside,
)
from irtrack.closedloop.sim.faults import FaultSchedule, check_faults
from irtrack.closedloop.sim.loop import SensorSample
from irtrack.closedloop.sim.span_priority import SPAN_PRIORITY, SpanPriority
from irtrack.io.recording import Recorder
from irtrack.pipeline.monitor import monitor_detections
from irtrack.pipeline.tracker import FrameResult, Tracker
from irtrack.records.errors import CalibrationError, ConfigError
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig
from irtrack.track.camera_health import CameraHealth
from irtrack.track.recalibration import Recalibration
from synthetic_data.renderer import Renderer
from synthetic_data.sensor_model import SensorModel
from synthetic_data.smartx_rig import bumped_rig
from synthetic_data.wing import (
    WingMotion,
    default_layout,
    led_normals_world,
    marker_positions_world,
)

log = logging.getLogger(__name__)

# Wind-tunnel-like rigid motion of the wing: slow pitch and a small heave vibration.
DEFAULT_MOTION = WingMotion(pitch_amplitude_deg=0.3, pitch_frequency_hz=0.7,
                            heave_amplitude_mm=0.4, heave_frequency_hz=11.0)
BASELINE_S = 0.2  # the recording of the unmorphed wing before the run [s]
BASELINE_FRAME0 = 2_000_000  # renderer frame index of its first frame (noise apart from the run)
LATENCY_STREAM = 0x4C41_54  # seed stream of the latency draws


@dataclass(frozen=True)
class LatencyModel:
    """Host processing time of one frame set, images -> z [s].

    kind "paper": drawn uniformly from [low_s, high_s] (Sun et al. 2022, Section III: total
    processing latency 5-7 ms); "fixed": always low_s; "measured": the host's own time for
    this frame set (perf_counter), which depends on the machine and its load, so runs do not
    repeat. The draws come from the sensor's seeded generator, one per frame set measured.
    """

    kind: str = "paper"
    low_s: float = 0.005
    high_s: float = 0.007

    def __post_init__(self):
        if self.kind not in ("paper", "fixed", "measured"):
            raise ConfigError(f"latency model must be 'paper', 'fixed:MS' or 'measured', found"
                              f" {self.kind!r}")
        if not (0 <= self.low_s <= self.high_s < 1.0):
            raise ConfigError(f"latency model {self.kind}: need 0 <= low <= high < 1000 ms,"
                              f" found {1e3 * self.low_s:g}-{1e3 * self.high_s:g} ms")

    @staticmethod
    def parse(text: str) -> LatencyModel:
        """'paper' | 'fixed:MS' | 'measured' -> LatencyModel; ConfigError naming the fix."""
        kind, _, value = str(text).strip().partition(":")
        if kind == "fixed":
            try:
                ms = float(value)
            except ValueError:
                ms = float("nan")
            if not 0 <= ms < 1000:
                raise ConfigError(f"latency model {text!r}: expected fixed:MS with 0 <= MS <"
                                  " 1000 milliseconds, e.g. fixed:6")
            return LatencyModel("fixed", ms / 1e3, ms / 1e3)
        if value or kind not in ("paper", "measured"):
            raise ConfigError(f"latency model {text!r}: expected paper (5-7 ms, the default),"
                              " fixed:MS (e.g. fixed:6) or measured (the host's time, not"
                              " reproducible)")
        return LatencyModel(kind)

    @property
    def label(self) -> str:
        if self.kind == "paper":
            return f"paper: uniform {1e3 * self.low_s:g}-{1e3 * self.high_s:g} ms"
        if self.kind == "fixed":
            return f"fixed {1e3 * self.low_s:g} ms"
        return "measured host time (not reproducible)"

    def processing_s(self, rng: np.random.Generator, host_s: float) -> float:
        """One frame set's processing time [s]; a draw is taken for every kind, so that
        the generator's stream does not depend on the kind."""
        draw = float(rng.uniform(self.low_s, self.high_s))
        if self.kind == "measured":
            return host_s
        return self.low_s if self.kind == "fixed" else draw


@dataclass(frozen=True)
class VisionTiming:
    """Delays of the vision path after the exposure [s] (the exposure itself is the
    renderer's SensorModel.exposure_s).

    transfer_s: camera readout and transfer to the host (Prime^x-like: ~1 ms).
    latency: host processing (LatencyModel; default the paper's 5-7 ms).
    """

    transfer_s: float = 0.001
    latency: LatencyModel = field(default_factory=LatencyModel)


@contextmanager
def note_if_slow(message: str, after_s: float = 2.0):
    """Log `message` (a warning: one line on stderr without logging set up) if the block
    is still running after `after_s` [s]; nothing when it is quick."""
    timer = threading.Timer(after_s, log.warning, (message,))
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def check_calibration_matches(calibrated: Rig, true_rig: Rig) -> None:
    """The calibration must describe the rig that renders: same names and sizes."""
    if calibrated.names != true_rig.names:
        raise CalibrationError(
            f"calibration cameras {calibrated.names} do not match the rig's {true_rig.names};"
            " calibrate this rig (irtrack-calibrate) or pass its calibration file"
        )
    for a, b in zip(calibrated, true_rig, strict=True):
        if a.size_px != b.size_px:
            raise CalibrationError(
                f"camera '{a.name}': calibration is for {a.size_px[0]}x{a.size_px[1]} px but"
                f" the camera has {b.size_px[0]}x{b.size_px[1]} px; recalibrate"
            )


def check_dark_cameras(dark_cameras: dict[str, float], true_rig: Rig) -> None:
    """Every camera to darken must be one of the rig's."""
    unknown = sorted(set(dark_cameras) - set(true_rig.names))
    if unknown:
        raise ConfigError(f"dark camera(s) {unknown} not in the rig ({true_rig.names})")


class VisionSensor:
    """Renders and measures the wing once per camera frame (the loop.Sensor protocol).

    Args:
        true_rig: the cameras that take the pictures.
        calibration: the rig the tracker believes in (default: true_rig).
        layout: the marker layout the tracker knows (default: the nominal wing).
        scene_layout: the LEDs as built, which the renderer draws (default: `layout`).
        baseline_s: length of the recording of the unmorphed wing before the run that
            the z baseline is captured from [s]; 0 = the layout's nominal shape.
        sensor: renderer's sensor model (default SensorModel()).
        render: "object" (sparse tiles) or "grayscale" (whole frames).
        timing: VisionTiming.
        motion: rigid motion of the wing (default DEFAULT_MOTION).
        dark_cameras: {camera name: time [s] from which it delivers black frames}.
        recorder: optional Recorder; a measured frame is logged when `record_every`
            frames have passed since the last one logged, images every `image_every`.
        seed: renderer noise and latency-model seed.
        calibration_info: what the report says about the calibration (its source, path
            and quality; self_calibration.CalibrationInfo.as_dict()).
        faults: the run's faults (faults.FaultSchedule); the loop applies the link ones.
        span_priority: SCHED_FIFO priority of the thread from the images to z (SpanPriority;
            default SPAN_PRIORITY), None = its normal policy throughout. The figures say
            which held (`span_priority.label`).
        camera_health: watch the cameras' reprojection residuals and drop the sightings of a
            camera found out of its calibration (CameraHealth on the calibration).
        recalibrate: continuous calibration (irtrack.track.recalibration; with camera_health):
            a camera found moved is re-estimated from the markers the others track, then
            used again; each change is a ``camera_events`` entry (action "re-estimated").

    Building one compiles the renderer's and the tracker's kernels (or loads them from numba's
    cache; a one-line note when that takes noticeable time) and records the unmorphed wing,
    so that none of it falls in the run.
    """

    def __init__(
        self,
        true_rig: Rig,
        calibration: Rig | None = None,
        *,
        layout: MarkerLayout | None = None,
        scene_layout: MarkerLayout | None = None,
        baseline_s: float = BASELINE_S,
        sensor: SensorModel | None = None,
        render: str = "object",
        timing: VisionTiming | None = None,
        motion: WingMotion = DEFAULT_MOTION,
        dark_cameras: dict[str, float] | None = None,
        recorder: Recorder | None = None,
        record_every: int = 10,
        image_every: int = 25,
        seed: int = 0,
        calibration_info: dict | None = None,
        faults: FaultSchedule | None = None,
        camera_health: bool = True,
        recalibrate: bool = True,
        span_priority: int | None = SPAN_PRIORITY,
    ):
        if render not in ("object", "grayscale"):
            raise ConfigError(f"render must be 'object' or 'grayscale', found {render!r}")
        self.faults = faults or FaultSchedule(())
        if render != "object" and self.faults.has("ghosts"):
            raise ConfigError("the ghosts fault draws on object-mode frames: use render 'object'")
        calibration = calibration or true_rig
        check_calibration_matches(calibration, true_rig)
        check_dark_cameras(dark_cameras or {}, true_rig)
        if not 0 <= baseline_s <= 10:
            raise ConfigError(f"baseline_s must be in [0, 10] s, found {baseline_s!r}")
        self.true_rig = true_rig
        self.calibration = calibration
        if calibration_info is None:
            calibration_info = {"source": "true rig" if calibration is true_rig else "given",
                                "path": None}
        self.calibration_info = dict(calibration_info)
        self.layout = layout or default_layout()
        self.scene_layout = scene_layout or self.layout
        if self.scene_layout.names != self.layout.names:
            raise ConfigError("scene_layout must hold the layout's markers in the same order")
        check_faults(self.faults.faults, true_rig.names, self.layout.names)
        self.renderer = Renderer(true_rig, sensor, seed=seed)
        self._renderers = {(): self.renderer}  # by the cameras bumped
        for f in self.faults.bump_faults():  # built now, not during the run
            self._renderer_at(f.start_s)
        self.render = render
        self.timing = timing or VisionTiming()
        self.motion = motion
        self.dark = dict(dark_cameras or {})
        self.recorder = recorder
        self.record_every = int(record_every)
        self.image_every = int(image_every)
        self._recorded = self._imaged = -(10**9)  # last frames logged / imaged
        self.frame_rate_hz = float(true_rig.metadata.get("frame_rate_hz", 250.0))
        self.exposure_s = float(self.renderer.sensor.exposure_s)
        self.rng = np.random.default_rng([int(seed), LATENCY_STREAM])
        self.host_s: list[float] = []  # measured: images -> z per frame set [s]
        self.host_cpu_s: list[float] = []  # this thread's CPU time in each of those [s]
        self.processing_s: list[float] = []  # modelled processing per frame set [s]
        self.render_s: list[float] = []  # simulated cameras per frame set [s]
        self.labeled_fraction: list[float] = []
        self.reprojection_px: list[float] = []
        self.first_observe_s: float | None = None  # perf_counter at the run's first frame
        with note_if_slow("compiling kernels (first run only) ...", after_s=1.0):
            self.warm_up()
        self.baseline = self.capture_baseline(baseline_s)
        self.tracker = Tracker(calibration, self.layout, baseline=self.baseline)
        self.health = CameraHealth(calibration) if camera_health else None
        self.recalibration = (Recalibration(calibration, health=self.health)
                              if camera_health and recalibrate else None)
        self.span_priority = SpanPriority(span_priority)
        self.camera_events: list[dict] = []  # cameras found out of their calibration
        if recorder is not None:
            recorder.log_rig(calibration)

    def _frames(self, frame: int, t_s: float, z_mm: np.ndarray, faulty: bool = False) -> list:
        """Every camera's frame of the wing as built at time t_s with displacements z_mm (with
        the run's camera faults when `faulty`)."""
        pose = self.motion.pose_at(t_s)
        points = marker_positions_world(self.scene_layout, z_mm, pose)
        normals = led_normals_world(self.scene_layout, pose)
        renderer = self.renderer
        if faulty and self.faults:
            points[self.faults.hidden_leds(frame, t_s, self.layout.names)] = np.nan
            renderer = self._renderer_at(t_s)
        if self.render == "object":
            frames, truth = renderer.render_object(frame, points, normals)
        else:
            frames, truth = renderer.render_grayscale(frame, points, normals)
        if faulty and self.faults:
            frames = self._camera_faults(frames, truth, frame, t_s)
        return frames

    def _renderer_at(self, t_s: float) -> Renderer:
        """The renderer of the rig as it is at t_s: the bumped cameras turned (same noise)."""
        bumps = self.faults.bumped(t_s)
        key = tuple(sorted(bumps))
        if key not in self._renderers:
            self._renderers[key] = Renderer(bumped_rig(self.true_rig, bumps),
                                            self.renderer.sensor, seed=self.renderer.seed)
        return self._renderers[key]

    def _camera_faults(self, frames: list, truth, frame: int, t_s: float) -> list:
        """Reflections beside the LEDs, then dark and dropped cameras."""
        for n, rng in self.faults.ghosts(frame, t_s):
            peak = np.where(truth.visible, truth.peak_dn, 0.0)
            frames = [add_reflections(fr, *reflections_beside(rng, n, truth.uv_px[c], peak[c],
                                                              truth.sigma_px[c]))
                      for c, fr in enumerate(frames)]
        dark = self.faults.dark_cameras(frame, t_s, self.true_rig.names)
        return [blank(fr) if cam.name in dark else fr
                for cam, fr in zip(self.true_rig, frames, strict=True)]

    def _track_unmorphed(self, tracker: Tracker, first_frame: int, n: int) -> list:
        """F_B positions (n_markers, 3) of `n` frame sets of the unmorphed wing (z = 0)
        just before the run, tracked by `tracker`."""
        zero = np.zeros(self.layout.n_stations)
        body = []
        for k in range(n):
            t_s = (k - n) / self.frame_rate_hz + self.exposure_s / 2
            result = tracker.process(self._frames(first_frame + k, t_s, zero), t_s)
            body.append(result.shape.points_body_mm)
        return body

    def warm_up(self) -> None:
        """Render and track two frame sets (acquisition, then tracking windows) on a
        throwaway tracker: numba compiles the kernels, or loads them from its cache, here
        and not in the run."""
        self._track_unmorphed(Tracker(self.calibration, self.layout), BASELINE_FRAME0 - 2, 2)

    def capture_baseline(self, duration_s: float) -> Baseline:
        """The z baseline from a recording of the unmorphed wing (z = 0) during the
        `duration_s` [s] before the run, tracked by a tracker of its own against the nominal
        layout, as irtrack-track --baseline-frames does (the first quarter, while the
        tracker settles, left out); 0 s gives the layout's nominal shape."""
        tracker = Tracker(self.calibration, self.layout)
        n = int(round(duration_s * self.frame_rate_hz))
        if n == 0:
            return Baseline(self.layout, fit=tracker.baseline.fit)
        body = self._track_unmorphed(tracker, BASELINE_FRAME0, n)
        return Baseline.capture(self.layout, np.stack(body[n // 4:]), fit=tracker.baseline.fit)

    def _darken(self, frames: list, t_s: float) -> list:
        return [blank(frame) if cam.name in self.dark and t_s >= self.dark[cam.name] else frame
                for cam, frame in zip(self.true_rig, frames, strict=True)]

    def observe(self, frame: int, t_mid_s: float, z_true_mm: np.ndarray) -> SensorSample:
        t_render = time.perf_counter()
        if self.first_observe_s is None:
            self.first_observe_s = t_render
        frames = self._darken(self._frames(frame, t_mid_s, z_true_mm, faulty=True), t_mid_s)
        self.render_s.append(time.perf_counter() - t_render)
        z_mm, result, host_s, cpu_s = self._measure(frames, t_mid_s)
        self.host_s.append(host_s)
        self.host_cpu_s.append(cpu_s)
        self.tracker.finish_set()  # the next set's levels, after z is out
        self.labeled_fraction.append(float(np.mean(result.measured)))
        self.reprojection_px.append(float(np.nanmean(result.reproj_px))
                                    if np.any(np.isfinite(result.reproj_px)) else np.nan)
        if self.recorder is not None and frame - self._recorded >= self.record_every:
            self._record(frame, t_mid_s, frames, result)
        tm = self.timing
        processing = tm.latency.processing_s(self.rng, host_s)
        spike = self.faults.processing_spike_s(t_mid_s) if self.faults else None
        processing = processing if spike is None else spike
        self.processing_s.append(processing)
        delay_s = self.exposure_s / 2 + tm.transfer_s + processing
        if self.health is not None:
            self._check_health(result, frames, t_mid_s + delay_s)
        return SensorSample(z_mm, delay_s)

    def _measure(self, frames: list, t_mid_s: float
                 ) -> tuple[np.ndarray, FrameResult, float, float]:
        """The frame set's z (12,) mm, the tracker's result, and the host time [s] from the
        images to z (wall clock) with the CPU time of this thread in it [s]: detection,
        correspondence, triangulation, labeling, the Kalman filters, the body frame and z
        (`Tracker.process` and `_measured_z_mm`), nothing before (rendering) or after
        (`Tracker.finish_set`, the figures, the recording, the camera monitor). The wall
        time less the CPU time is time the thread waited (for a CPU other processes held).
        Python's cyclic garbage collector is held off for that span: a collection that falls
        due in it runs at the first allocation after it, between sets; and the thread holds
        its CPU at real-time priority (`span_priority`), so that no other process on the
        machine preempts it there."""
        collecting = gc.isenabled()
        gc.disable()
        self.span_priority.enter()
        try:
            cpu0 = time.thread_time()
            t0 = time.perf_counter()
            result = self.tracker.process(frames, t_mid_s)
            z_mm = self._measured_z_mm(result)
            host_s = time.perf_counter() - t0
            cpu_s = time.thread_time() - cpu0
        finally:
            self.span_priority.leave()
            if collecting:
                gc.enable()
        return z_mm, result, host_s, cpu_s

    def _measured_z_mm(self, result: FrameResult) -> np.ndarray:
        """z (12,) mm from the markers measured in this frame set: a marker the tracker only
        predicted (hidden, bridged by its filter) neither gives its station's z nor enters
        F_B (a world-frame prediction misses the wing's vibration by ~0.5 mm); the controller
        takes a station without a measurement as missing."""
        if result.measured.all():
            return np.asarray(result.z_mm, dtype=np.float64)
        points = np.where(result.measured[:, None], result.points_world_mm, np.nan)
        return np.asarray(self.baseline.shape(points).z_mm, dtype=np.float64)

    def _check_health(self, result: FrameResult, frames: list, known_s: float) -> None:
        """Feed the camera monitor; a camera found out of its calibration is reported (at
        known_s, when the host has the frame set's result) and its sightings dropped. A camera
        that sent light but whose tracking windows found nothing (its blobs are not where
        the calibration expects them) is searched whole for the monitor."""
        recal = self.recalibration
        skip = () if recal is not None else {c for c, cam in enumerate(self.true_rig)
                                             if cam.name in self.health.moved}
        dets = monitor_detections(result.detections, frames, self.tracker.config.detector, skip)
        if recal is None:
            events = self.health.update(result, dets)
        else:
            seen = len(self.health.events)
            for change in recal.update(result, dets):
                self.tracker.recalibrated(recal.rig)
                self.tracker.exclude_cameras(self.tracker.excluded - {change.camera})
                self.camera_events.append(dict(change.as_dict(), reported_s=known_s,
                                               action="re-estimated"))
                log.warning(change.message)
                if self.recorder is not None:
                    self.recorder.log_event(change.message, known_s)
            events = self.health.events[seen:]
        for event in events:
            self.tracker.exclude_cameras(self.tracker.excluded | {event.camera})
            doc = dict(event.as_dict(), reported_s=known_s, action="sightings dropped")
            self.camera_events.append(doc)
            log.warning(event.message)
            if self.recorder is not None:
                self.recorder.log_event(event.message, known_s)

    def _record(self, frame: int, t_s: float, frames: list, result: FrameResult) -> None:
        rec = self.recorder
        self._recorded = frame
        rec.set_frame(frame, t_s)
        names = list(self.layout.names)
        labeled = result.points_world_mm
        for cam, det, img in zip(self.tracker.rig, result.detections, frames, strict=True):
            rec.log_detections(cam.name, det.uv_px, det.flags)
            rec.log_reprojected(cam.name, cam.project(labeled))
            if frame - self._imaged >= self.image_every:
                rec.log_image(cam.name, img)  # an ObjectFrame is reduced tile by tile
        if frame - self._imaged >= self.image_every:
            self._imaged = frame
        rec.log_markers(labeled, names, result.unlabeled_world_mm,
                        named=tuple(self.layout.body_frame_indices))
        body = result.body_frame
        te = labeled[self.layout.trailing_edge_indices]
        if body is not None:
            rec.log_wing(te, body.R_world_from_body, body.r_BC_mm)
        else:
            rec.log_wing(te, np.full((3, 3), np.nan), np.full(3, np.nan))
