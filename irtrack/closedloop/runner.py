"""The main job: IM-NDI closing the loop through the cameras (`irtrack-run`).

    plant (1.5 kHz) -> LEDs -> 5 cameras at 250 FPS (object mode) -> detection ->
    correspondence, triangulation, labeling -> F_B -> z -> available after
    exposure/2 + transfer + modelled host processing -> 60 Hz link (ZOH) -> controller -> servos

`run_vision_case(scenario)` takes a Scenario with sensor "vision", runs it through a
VisionSensor (factories.make_vision_sensor: irtrack's own calibration, the glued LEDs, the
baseline captured before the run), optionally records it to Rerun (the loop's time series on
sim_time via `record_series`) and gives (cases.CaseFigures, VisionFigures, loop.LoopResult,
Recorder or None). VisionFigures holds what the JSON reports beside the case figures:
real-time factor, measured host latency percentiles (ms) beside the modelled processing,
vision error against the plant's truth (mm RMS), labeled fraction, mean reprojection error
(px), every delay (ms) and the calibration the tracker used.

Set-up work (the calibration, the baseline recording, compiling numba's kernels, the
controller's identification) happens before the loop; `rtf` and `wall_s` time the loop alone,
from the first camera frame to the end.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from irtrack.closedloop.cases import run_case
from irtrack.closedloop.factories import make_vision_sensor
from irtrack.closedloop.vision_sensor import note_if_slow
from irtrack.errors import ConfigError
from irtrack.recording import Recorder
from synthetic_data.plant import MorphingPlant, PlantParams

SERIES_GROUPS = ["z", "servo", "rls", "latency"]


@dataclass(frozen=True)
class VisionFigures:
    """What a vision run reports (JSON keys of `irtrack-run --json`).

    latency_ms_p50 / _p99: the host's measured time, images -> z, per frame set (reported,
    not used unless the latency model is "measured"); delay_ms["processing_p50"] and
    ["processing_p99"]: the modelled processing the loop used; latency_model: its label;
    calibration: self_calibration.CalibrationInfo as a dict; camera_events: the cameras found
    out of their calibration ({camera, kind, time_s, residual_px, reported_s, action}).
    """

    rtf: float
    wall_s: float
    simulated_s: float
    latency_ms_p50: float
    latency_ms_p99: float
    render_ms_p50: float
    measurement_rms_error_mm: float
    measurement_rms_error_controlled_mm: float
    labeled_fraction: float
    mean_reprojection_px: float
    delay_ms: dict
    latency_model: str
    calibration: dict
    camera_events: tuple = ()


def vision_figures(sensor, result, wall_s: float, simulated_s: float) -> VisionFigures:
    """Latency, vision error vs the plant truth and speed of one run."""
    host_ms = 1e3 * np.asarray(sensor.host_s)
    model_ms = 1e3 * np.asarray(sensor.processing_s)
    err = result.frame_z_measured_mm - result.frame_z_true_mm
    ok = np.isfinite(err)
    ci = list(result.controlled_stations)
    tm = sensor.timing
    age = result.age_s[result.fresh]
    return VisionFigures(
        rtf=simulated_s / wall_s,
        wall_s=wall_s,
        simulated_s=simulated_s,
        latency_ms_p50=float(np.percentile(host_ms, 50)),
        latency_ms_p99=float(np.percentile(host_ms, 99)),
        render_ms_p50=float(1e3 * np.median(sensor.render_s)),
        measurement_rms_error_mm=float(np.sqrt(np.mean(err[ok] ** 2))),
        measurement_rms_error_controlled_mm=float(np.sqrt(np.nanmean(err[:, ci] ** 2))),
        labeled_fraction=float(np.mean(sensor.labeled_fraction)),
        mean_reprojection_px=float(np.nanmean(sensor.reprojection_px)),
        delay_ms={
            "exposure_midpoint": 1e3 * sensor.exposure_s / 2,
            "transfer": 1e3 * tm.transfer_s,
            "processing_p50": float(np.percentile(model_ms, 50)),
            "processing_p99": float(np.percentile(model_ms, 99)),
            "link_period": 1e3 / result.timing["link_rate_hz"],
            "age_at_control_mean": float(1e3 * np.nanmean(age)),
            "age_at_control_max": float(1e3 * np.nanmax(age)),
        },
        latency_model=tm.latency.label,
        calibration=dict(sensor.calibration_info),
        camera_events=tuple(getattr(sensor, "camera_events", ())),
    )


def warm_up_plant(params: PlantParams) -> None:
    """Compile the plant's kernel (or load it from numba's cache) on a throwaway plant."""
    MorphingPlant(params).advance(np.zeros(12), 1)


def record_series(recorder: Recorder, result) -> None:
    """The loop's time series on sim_time: z_ref / measured / true, servos, RLS, delays."""
    ci = list(result.controlled_stations)
    names = [f"z{i + 1}" for i in ci]
    t = result.t_s
    seen = np.isfinite(result.frame_processing_s)  # frames the host measured
    t_seen = result.frame_t_mid_s[seen]
    recorder.log_series("z/ref", t_seen, result.frame_z_ref_mm[seen], names)
    recorder.log_series("z/measured", t_seen, result.frame_z_measured_mm[seen][:, ci], names)
    recorder.log_series("z/true", result.fine_t_s[::10], result.fine_z_mm[::10][:, ci], names)
    recorder.log_series("servo", t, result.u_deg[:, ci], [f"u{i + 1}_deg" for i in ci])
    recorder.log_series("rls", t, result.rls_error_mm, [f"eps_{n}_mm" for n in names])
    recorder.log_series("latency", t_seen, 1e3 * result.frame_processing_s[seen],
                        ["available_after_ms"])
    recorder.log_series("latency", t, 1e3 * result.age_s, ["age_at_control_ms"])


def run_vision_case(scenario, params=None, rrd: Path | None = None, spawn: bool = False,
                    serve_web: bool = False):
    """One closed-loop case through the cameras; returns (CaseFigures, VisionFigures,
    LoopResult, Recorder or None)."""
    if scenario.sensor != "vision":
        raise ConfigError(f"run_vision_case needs sensor 'vision', found {scenario.sensor!r}")
    recorder = None
    if rrd is not None or spawn or serve_web:
        recorder = Recorder(rrd, spawn=spawn, serve_web=serve_web)
    params = params or PlantParams.from_toml()
    sensor = make_vision_sensor(scenario, recorder)
    with note_if_slow("compiling the plant's kernel (first run only) ...", after_s=1.0):
        warm_up_plant(params)
    fig, result = run_case(scenario, params, sensor=sensor)
    end = time.perf_counter()
    wall = end - (sensor.first_observe_s or end)
    vis = vision_figures(sensor, result, wall, scenario.total_s)
    if recorder is not None:
        record_series(recorder, result)
        recorder.close(SERIES_GROUPS)
    return fig, vis, result, recorder
