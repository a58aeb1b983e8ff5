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

The measured host latency (latency_ms_p50 / _p99, over every frame set the host measured,
the run's first, which acquires the wing, included) is the wall-clock time of
VisionSensor._measure: from the frame set's images to its z, i.e. detection (the tracking
windows, a full search when one is due, the periodic refresh's scan), undistortion,
correspondence, triangulation, labeling, the Kalman filters, the body frame and z. It leaves
out what comes before (rendering the images) and what comes after z is out: the tracker's
work for the next set (Tracker.finish_set: a refreshed camera's levels), the per-set figures,
the recording's logging and the camera monitor. Python's garbage collector does not run
within that span (its collections fall between sets), and the objects built during set-up
are frozen out of its collections for the run (gc.freeze). The thread runs the span at
real-time priority where the system allows it (SCHED_FIFO 1; latency_priority says which
held): on a loaded machine the slow spans were those another process's time slice landed in
(their wall time far above their CPU time, latency_cpu_ms_*). It is reported, never fed back
into the simulation (unless the latency model is "measured").
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller import HorizonConfig
from irtrack.closedloop.experiments.cases import run_case
from irtrack.closedloop.experiments.factories import CONTROLLER_LABELS, make_vision_sensor
from irtrack.closedloop.sim.faults import parse_faults
from irtrack.closedloop.sim.loop import CONTROLLED
from irtrack.closedloop.sim.span_priority import SPAN_PRIORITY
from irtrack.closedloop.sim.vision_sensor import note_if_slow
from irtrack.io.recording import Recorder
from irtrack.io.recording_style import (
    CHANNEL_COLORS,
    LIMIT_COLORS,
    PALETTE,
    SeriesStyle,
    role_style,
)
from irtrack.records.errors import ConfigError
from synthetic_data.plant import MorphingPlant, PlantParams

SERIES_GROUPS = [*(f"z{i + 1}" for i in CONTROLLED), "servo", "rls", "latency"]


@dataclass(frozen=True)
class VisionFigures:
    """What a vision run reports (JSON keys of `irtrack-run --json`).

    latency_ms_p50 / _p99: the host's measured time, images -> z, per frame set (reported,
    not used unless the latency model is "measured"); latency_cpu_ms_p50 / _p99: the CPU
    time the host's thread spent in those spans (the rest of a span is time it waited for
    a CPU that other processes held: the machine's load, not the pipeline);
    latency_priority: the thread's scheduling in those spans (vision_sensor.SpanPriority);
    delay_ms["processing_p50"] and ["processing_p99"]: the modelled processing the loop
    used; latency_model: its label;
    calibration: self_calibration.CalibrationInfo as a dict; camera_events: the cameras found
    out of their calibration ({camera, kind, time_s, residual_px, reported_s, action}).
    """

    rtf: float
    wall_s: float
    simulated_s: float
    latency_ms_p50: float
    latency_ms_p99: float
    latency_cpu_ms_p50: float
    latency_cpu_ms_p99: float
    latency_priority: str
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
    cpu_ms = 1e3 * np.asarray(getattr(sensor, "host_cpu_s", sensor.host_s))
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
        latency_cpu_ms_p50=float(np.percentile(cpu_ms, 50)),
        latency_cpu_ms_p99=float(np.percentile(cpu_ms, 99)),
        latency_priority=(sensor.span_priority.label if hasattr(sensor, "span_priority")
                          else "normal"),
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


def record_series(recorder: Recorder, result, scenario=None, fig=None, vision=None,
                  servo_limit_deg: float | None = None) -> None:
    """The loop's time series on sim_time, one plot each (units in the plot names): per
    controlled station zN reference / measured (the frames the host measured) / true (the
    plant, 150 Hz); the servo commands with the limits; the RLS prediction error; the delays.
    With the scenario: its phases (the IM-NDI warm-up, the disturbance, a dark camera) and,
    with the figures (cases.CaseFigures, VisionFigures), the run's description."""
    ci = list(result.controlled_stations)
    t = result.t_s
    seen = np.isfinite(result.frame_processing_s)  # frames the host measured
    t_seen = result.frame_t_mid_s[seen]
    for k, i in enumerate(ci):
        z = f"z{i + 1}"
        recorder.series_view(z, f"{z}: reference, measured, true [mm]",
                             y_range=None if scenario is None else
                             (-1.25 * scenario.amplitude_mm, 1.25 * scenario.amplitude_mm),
                             share=2.8)
        recorder.log_series(z, t_seen, result.frame_z_ref_mm[seen][:, k],
                            styles=[role_style(z, "reference")], entities=["reference"])
        recorder.log_series(z, t_seen, result.frame_z_measured_mm[seen][:, i],
                            styles=[role_style(z, "measured")], entities=["measured"])
        recorder.log_series(z, result.fine_t_s[::10], result.fine_z_mm[::10][:, i],
                            styles=[role_style(z, "true")], entities=["true"])
    recorder.series_view("servo", "servo commands [deg]", y_range=None
                         if servo_limit_deg is None else (-1.2 * servo_limit_deg,
                                                          1.2 * servo_limit_deg),
                         share=2.2)
    recorder.log_series("servo", t, result.u_deg[:, ci],
                        styles=[SeriesStyle(f"u{i + 1} command", CHANNEL_COLORS[k])
                                for k, i in enumerate(ci)],
                        entities=[f"u{i + 1}" for i in ci])
    if servo_limit_deg is not None:
        limits = np.array([[servo_limit_deg, -servo_limit_deg]]).repeat(2, axis=0)
        recorder.log_series("servo", t[[0, -1]], limits, entities=["limit_high", "limit_low"],
                            styles=[SeriesStyle(f"{s}{servo_limit_deg:g} deg limit", c, 1.0)
                                    for s, c in zip("+-", LIMIT_COLORS, strict=True)])
    recorder.series_view("rls", "RLS one-step prediction error [mm]", share=1.5)
    recorder.log_series("rls", t, result.rls_error_mm,
                        styles=[SeriesStyle(f"z{i + 1} prediction error", CHANNEL_COLORS[k])
                                for k, i in enumerate(ci)],
                        entities=[f"eps_z{i + 1}" for i in ci])
    recorder.series_view("latency", "delays [ms]", beside="rls")
    recorder.log_series("latency", t_seen, 1e3 * result.frame_processing_s[seen],
                        styles=[SeriesStyle("exposure midpoint to host", PALETTE[2])],
                        entities=["available_after"])
    recorder.log_series("latency", t, 1e3 * result.age_s,
                        styles=[SeriesStyle("age at control", PALETTE[3])],
                        entities=["age_at_control"])
    if scenario is not None:
        _record_phases(recorder, result, scenario)
        if fig is not None:
            recorder.log_description(_description(scenario, result, fig, vision))


def _warmup_end_s(result, scenario) -> float | None:
    """When the recommended IM-NDI closes its loop: after HorizonConfig.warmup_samples
    measured samples (s), None for a controller without a warm-up."""
    if scenario.controller != "imndi":
        return None
    measured = np.nonzero(result.fresh & ~result.held)[0]
    n = HorizonConfig().warmup_samples
    return float(result.t_s[measured[n]]) if len(measured) > n else None


def _record_phases(recorder: Recorder, result, scenario) -> None:
    """Warm-up, disturbance, a dark camera and each fault as lanes of the phases view."""
    end = float(result.t_s[-1])
    law = f"closed loop: {scenario.controller}"
    warm = _warmup_end_s(result, scenario)
    recorder.log_phases("controller", [(0.0, "warm-up: FF + excitation"), (warm, law)]
                        if warm is not None else [(0.0, law)],
                        {"warm-up: FF + excitation": PALETTE[1], law: PALETTE[2]})
    if scenario.disturbed:
        on, off = scenario.disturbance_on_s, min(scenario.disturbance_off_s, end)
        changes = [(0.0, "off"), (on, "modules 1, 3 driven")] + ([(off, "off")] if off < end
                                                                  else [])
        recorder.log_phases("disturbance", changes,
                            {"off": PALETTE[7], "modules 1, 3 driven": PALETTE[3]})
    if scenario.dark_camera:
        dark = f"{scenario.dark_camera} dark"
        recorder.log_phases("cameras", [(0.0, "all cameras"), (scenario.dark_at_s, dark)],
                            {"all cameras": PALETTE[7], dark: PALETTE[3]})
    for k, fault in enumerate(parse_faults(getattr(scenario, "faults", ()))):
        changes = [(0.0, "none"), (fault.start_s, fault.spec)]
        if fault.end_s < end:
            changes.append((fault.end_s, "none"))
        recorder.log_phases(f"fault_{k + 1}", changes, {"none": PALETTE[7],
                                                        fault.spec: PALETTE[3]})


def _description(scenario, result, fig, vision) -> str:
    """Markdown: the figures, the scenario, the controller, the calibration, how to read."""
    warm = _warmup_end_s(result, scenario)
    dist = (f"modules 1 and 3 driven {scenario.disturbance_on_s:.1f}-"
            f"{min(scenario.disturbance_off_s, scenario.total_s):.1f} s"
            if scenario.disturbed else "none")
    lines = [
        f"### {scenario.controller}, omega {scenario.omega_rad_s:g} rad/s, "
        f"A {scenario.amplitude_mm:g} mm, seed {scenario.seed}",
        f"**Figures** (steady window, mean of the two channels): W_b {fig.W_b_mm:.3f} mm, "
        f"L_b {fig.L_b_mm:.3f} mm, RMS {fig.rms_mm:.3f} mm; command increment RMS "
        f"{fig.du_rms_deg:.2f} deg per sample ({fig.du_rms_run_deg:.2f} over the whole run), "
        f"{fig.at_limit_pct:.1f} % of samples at a servo limit.",
        f"**Scenario**: {scenario.total_s:.1f} s simulated, sensor {scenario.sensor}; "
        f"disturbance: {dist}"
        + (f"; {scenario.dark_camera} dark from {scenario.dark_at_s:g} s"
           if scenario.dark_camera else "")
        + (f"; faults {', '.join(scenario.faults)}" if getattr(scenario, "faults", ()) else "")
        + f"; steady window from {scenario.settle_s:g} s.",
        f"**Controller**: {CONTROLLER_LABELS[scenario.controller]}."
        + (f" Warm-up 0-{warm:.1f} s: FF plus a band-limited excitation, then the law."
           if warm is not None else ""),
    ]
    if vision is not None:
        cal = vision.calibration
        quality = (f", mean wand error {cal['mean_wand_error_mm']:.4f} mm"
                   if cal.get("mean_wand_error_mm") is not None else "")
        lines.append(f"**Calibration**: {cal.get('source')}{quality}.")
        lines.append(
            f"**Vision**: z error {vision.measurement_rms_error_mm:.4f} mm RMS against the "
            f"plant, {100 * vision.labeled_fraction:.1f} % of markers labeled, reprojection "
            f"{vision.mean_reprojection_px:.3f} px, real-time factor {vision.rtf:.2f}.")
    lines.append(
        "**Reading the views**: in the z plots grey is the reference, blue the measurement, "
        "thin orange the plant's truth. In the camera views the LEDs are white (shown at 1/4 "
        "resolution, each spot the brightest of its 4 x 4 pixels, widened by two), blue dots "
        "are the detected centroids and green squares the labeled markers projected back. "
        "The phases lanes mark the warm-up, the disturbance and faults.")
    return "\n\n".join(lines)


HOST_PRIORITIES = ("realtime", "normal")  # irtrack-run --host-priority


def run_vision_case(scenario, params=None, rrd: Path | None = None, spawn: bool = False,
                    serve_web: bool = False, realtime: bool = True):
    """One closed-loop case through the cameras; returns (CaseFigures, VisionFigures,
    LoopResult, Recorder or None). realtime: the timed span images -> z at real-time
    priority where the system allows it (span_priority.SpanPriority), else the thread's own;
    the simulation is the same either way."""
    if scenario.sensor != "vision":
        raise ConfigError(f"run_vision_case needs sensor 'vision', found {scenario.sensor!r}")
    recorder = None
    if rrd is not None or spawn or serve_web:
        recorder = Recorder(rrd, spawn=spawn, serve_web=serve_web)
    params = params or PlantParams.from_toml()
    sensor = make_vision_sensor(scenario, recorder, SPAN_PRIORITY if realtime else None)
    with note_if_slow("compiling the plant's kernel (first run only) ...", after_s=1.0):
        warm_up_plant(params)
    gc.collect()  # set-up garbage gone, then the survivors kept out of the run's collections
    gc.freeze()
    try:
        fig, result = run_case(scenario, params, sensor=sensor)
    finally:
        gc.unfreeze()
    end = time.perf_counter()
    wall = end - (sensor.first_observe_s or end)
    vis = vision_figures(sensor, result, wall, scenario.total_s)
    if recorder is not None:
        record_series(recorder, result, scenario, fig, vis, params.servo_limit_deg)
        recorder.close(SERIES_GROUPS)
    return fig, vis, result, recorder
