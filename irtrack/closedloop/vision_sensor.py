"""The vision pipeline as the closed loop's sensor: plant z -> LEDs -> five cameras
-> detection -> reconstruction -> z in F_B.

``VisionSensor.observe(frame, t_mid_s, z_true_mm (12,) mm)`` gives a loop.SensorSample:
the measured z (12,) mm in F_B (NaN where a station is not seen) and the time from the
exposure midpoint until it is on the host, s. It also keeps per-frame figures (host and
render times in s, labeled fraction, mean reprojection error in px).

Per camera frame (250 FPS):
  1. LED positions from the plant's true z[12] and the wing's rigid motion
     (synthetic_data.wing) at the exposure midpoint;
  2. the renderer draws every camera's frame (object mode by default: only the
     tiles with LED light; `render="grayscale"` draws whole frames);
  3. irtrack.pipeline.Tracker detects, corresponds, triangulates, labels and
     fits F_B, with the rig from the calibration file (or the true rig);
  4. the sample is available after: half the exposure + camera transfer + host
     processing (measured with perf_counter, or drawn from `latency_model_s`).

A camera can be darkened from a given time on (`dark_cameras`), to show that the
loop keeps running on the cameras that remain.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from irtrack.closedloop.loop import SensorSample
from irtrack.errors import CalibrationError, ConfigError
from irtrack.frames import ObjectFrame
from irtrack.pipeline import FrameResult, Tracker
from irtrack.recording import Recorder
from irtrack.rig import Rig
from synthetic_data.renderer import Renderer
from synthetic_data.sensor_model import SensorModel
from synthetic_data.wing import (
    WingMotion,
    default_layout,
    led_normals_world,
    marker_positions_world,
)

# Wind-tunnel-like rigid motion of the wing: slow pitch and a small heave vibration.
DEFAULT_MOTION = WingMotion(pitch_amplitude_deg=0.3, pitch_frequency_hz=0.7,
                            heave_amplitude_mm=0.4, heave_frequency_hz=11.0)


@dataclass(frozen=True)
class VisionTiming:
    """Delays of the vision path after the exposure [s] (the exposure itself is the
    renderer's SensorModel.exposure_s).

    transfer_s: camera readout and transfer to the host (Prime^x-like: ~1 ms).
    latency_model_s: (low, high) host processing drawn uniformly instead of the
        measured host time (Sun et al. 2022 report 5-7 ms), or None = measured.
    """

    transfer_s: float = 0.001
    latency_model_s: tuple[float, float] | None = None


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


class VisionSensor:
    """Renders and measures the wing once per camera frame (the loop.Sensor protocol).

    Args:
        true_rig: the cameras that take the pictures.
        calibration: the rig the tracker believes in (default: true_rig).
        sensor: renderer's sensor model (default SensorModel()).
        render: "object" (sparse tiles) or "grayscale" (whole frames).
        timing: VisionTiming.
        motion: rigid motion of the wing (default DEFAULT_MOTION).
        dark_cameras: {camera name: time [s] from which it delivers black frames}.
        recorder: optional Recorder; a measured frame is logged when `record_every`
            frames have passed since the last one logged, images every `image_every`.
        seed: renderer noise and latency-model seed.
    """

    def __init__(
        self,
        true_rig: Rig,
        calibration: Rig | None = None,
        *,
        sensor: SensorModel | None = None,
        render: str = "object",
        timing: VisionTiming | None = None,
        motion: WingMotion = DEFAULT_MOTION,
        dark_cameras: dict[str, float] | None = None,
        recorder: Recorder | None = None,
        record_every: int = 10,
        image_every: int = 250,
        seed: int = 0,
    ):
        if render not in ("object", "grayscale"):
            raise ConfigError(f"render must be 'object' or 'grayscale', found {render!r}")
        calibration = calibration or true_rig
        check_calibration_matches(calibration, true_rig)
        unknown = sorted(set(dark_cameras or {}) - set(true_rig.names))
        if unknown:
            raise ConfigError(f"dark camera(s) {unknown} not in the rig ({true_rig.names})")
        self.true_rig = true_rig
        self.layout = default_layout()
        self.renderer = Renderer(true_rig, sensor, seed=seed)
        self.tracker = Tracker(calibration, self.layout)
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
        self.rng = np.random.default_rng(seed)
        self.host_s: list[float] = []  # images -> z per frame set [s]
        self.render_s: list[float] = []  # simulated cameras per frame set [s]
        self.labeled_fraction: list[float] = []
        self.reprojection_px: list[float] = []
        if recorder is not None:
            recorder.log_rig(calibration)

    def _darken(self, frames: list, t_s: float) -> list:
        out = []
        for cam, frame in zip(self.true_rig, frames, strict=True):
            if cam.name in self.dark and t_s >= self.dark[cam.name]:
                if isinstance(frame, ObjectFrame):
                    frame = ObjectFrame(cam.name, cam.size_px, frame.tile_px,
                                        np.zeros((0, 2), np.int32),
                                        np.zeros((0, frame.tile_px, frame.tile_px), np.uint8),
                                        frame.background_dn)
                else:
                    frame = np.zeros_like(frame)
            out.append(frame)
        return out

    def observe(self, frame: int, t_mid_s: float, z_true_mm: np.ndarray) -> SensorSample:
        pose = self.motion.pose_at(t_mid_s)
        points = marker_positions_world(self.layout, z_true_mm, pose)
        normals = led_normals_world(self.layout, pose)
        t_render = time.perf_counter()
        if self.render == "object":
            frames, _ = self.renderer.render_object(frame, points, normals)
        else:
            frames, _ = self.renderer.render_grayscale(frame, points, normals)
        frames = self._darken(frames, t_mid_s)
        t0 = time.perf_counter()
        self.render_s.append(t0 - t_render)
        result = self.tracker.process(frames, t_mid_s)
        host_s = time.perf_counter() - t0
        self.host_s.append(host_s)
        self.labeled_fraction.append(float(np.mean(result.measured)))
        self.reprojection_px.append(float(np.nanmean(result.reproj_px))
                                    if np.any(np.isfinite(result.reproj_px)) else np.nan)
        if self.recorder is not None and frame - self._recorded >= self.record_every:
            self._record(frame, t_mid_s, frames, result)
        tm = self.timing
        if tm.latency_model_s is None:
            processing = host_s
        else:
            processing = float(self.rng.uniform(*tm.latency_model_s))
        return SensorSample(np.asarray(result.z_mm, dtype=np.float64),
                            self.exposure_s / 2 + tm.transfer_s + processing)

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
                rec.log_image(cam.name, img.to_image() if isinstance(img, ObjectFrame) else img)
        if frame - self._imaged >= self.image_every:
            self._imaged = frame
        rec.log_markers(labeled, names, result.unlabeled_world_mm)
        body = result.body_frame
        te = labeled[self.layout.trailing_edge_indices]
        if body is not None:
            rec.log_wing(te, body.R_world_from_body, body.r_BC_mm)
        else:
            rec.log_wing(te, np.full((3, 3), np.nan), np.full(3, np.nan))
