"""One tracking case: a Scenario in, its figures and time series out.

``run_case(scenario)`` builds the controller and sensor by name (factories), runs the loop on
the plant and returns (CaseFigures, loop.LoopResult). The controller is given what
``identification_for(scenario)`` identified through a sensor of the same kind, built for the
scenario's set-up (cached per plant and set-up, as a real experiment identifies once before
its runs). The figures are computed on the camera
frames over the steady window [settle_s, end): measurement vs the reference at the exposure
midpoint, per channel (stations 3 and 4), then averaged over the two channels: W_b and L_b
(Sun et al. 2022, Fig. 8; mm), RMS tracking error (mm), measurement age at control time and
processing latency (s).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from controller import backlash_metrics, rms_error
from irtrack.closedloop.experiments.factories import CONTROLLERS, SENSORS
from irtrack.closedloop.experiments.identification import Identification, identify
from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.closedloop.sim.loop import (
    CONTROLLED,
    NEIGHBOURS,
    Disturbance,
    LoopConfig,
    LoopResult,
    Sensor,
    one_blas_thread,
    run_loop,
)
from synthetic_data.plant import MorphingPlant, PlantParams


@dataclass(frozen=True)
class CaseFigures:
    """Figures of one run (mm): mean over the two channels; per channel in *_per_channel.

    Command activity of the controlled servos (deg; link samples): du_rms_deg, the RMS of the
    command increment u[k] - u[k-1] per sample, and at_limit_pct, the share of samples (%)
    with the command at a servo limit, over the steady window; du_rms_run_deg and
    at_limit_run_pct over the whole run (a warm-up included).
    """

    controller: str
    omega: float
    disturbed: bool
    W_b_mm: float
    L_b_mm: float
    rms_mm: float
    W_b_per_channel_mm: tuple[float, float]
    L_b_per_channel_mm: tuple[float, float]
    rms_per_channel_mm: tuple[float, float]
    mean_age_s: float
    max_age_s: float
    mean_processing_s: float
    held_samples: int
    seed: int
    du_rms_deg: float = float("nan")
    du_rms_per_channel_deg: tuple[float, float] = (float("nan"), float("nan"))
    at_limit_pct: float = float("nan")
    du_rms_run_deg: float = float("nan")
    at_limit_run_pct: float = float("nan")

    def as_dict(self) -> dict:
        return asdict(self)


def reference_fn(scenario: Scenario) -> Callable[[np.ndarray], np.ndarray]:
    """t (k,) s -> (k, 2) mm: A sin(omega t) on both controlled stations."""
    a, w = scenario.amplitude_mm, scenario.omega_rad_s

    def reference(t_s):
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        return np.repeat((a * np.sin(w * t))[:, None], 2, axis=1)

    return reference


_IDENTIFIED: dict[tuple, Identification] = {}


def setup_scenario(scenario: Scenario) -> Scenario:
    """The scenario that stands for a run's set-up: its sensor settings, seeded by the set-up
    seed, without the run's own settings (controller, reference, disturbance, faults)."""
    return Scenario(sensor=scenario.sensor, seed=scenario.setup, render=scenario.render,
                    calibration=scenario.calibration, latency_model=scenario.latency_model)


def identification_for(scenario: Scenario, params: PlantParams) -> Identification:
    """What the controllers are given for this scenario, identified through a fresh sensor of
    the scenario's kind and set-up (cached per plant and set-up)."""
    setup = setup_scenario(scenario)
    key = (params, setup)
    if key not in _IDENTIFIED:
        with one_blas_thread():
            _IDENTIFIED[key] = identify(params, SENSORS[setup.sensor](setup, params),
                                        setup.sensor)
    return _IDENTIFIED[key]


def run_case(
    scenario: Scenario, params: PlantParams | None = None, controller_overrides: dict | None = None,
    sensor: Sensor | None = None, ident: Identification | None = None,
) -> tuple[CaseFigures, LoopResult]:
    """Run one tracking scenario; return its figures and the full time series.

    sensor: a ready sensor (e.g. a VisionSensor with a recorder); default: built from
    ``scenario.sensor``. ident: what the controller is given; default
    ``identification_for(scenario, params)``.
    """
    params = params or PlantParams.from_toml()
    ident = ident or identification_for(scenario, params)
    make = CONTROLLERS[scenario.controller]
    ctrl = make(params, ident, scenario.seed, **(controller_overrides or {}))
    result = run_with(scenario, params, ctrl, sensor)
    return figures(scenario, result, getattr(ctrl, "n_held", 0), params.servo_limit_deg), result


def run_with(scenario: Scenario, params: PlantParams, controller,
             sensor: Sensor | None = None) -> LoopResult:
    """The loop of one scenario with a ready controller (e.g. one whose step is logged)."""
    sensor = sensor or SENSORS[scenario.sensor](scenario, params)
    disturbance = (Disturbance(t_on_s=scenario.disturbance_on_s,
                               t_off_s=scenario.disturbance_off_s)
                   if scenario.disturbed else None)
    extra = NEIGHBOURS if getattr(controller, "n_extra", 0) else ()
    cfg = LoopConfig(
        duration_s=scenario.total_s, seed=scenario.seed, controlled_stations=CONTROLLED,
        extra_stations=extra, exposure_s=getattr(sensor, "exposure_s", LoopConfig.exposure_s),
        frames=scenario.frames if scenario.frames != "auto"
        else ("newest" if scenario.sensor == "vision" else "every"),
    )
    with one_blas_thread():
        return run_loop(MorphingPlant(params), sensor, controller, reference_fn(scenario), cfg,
                        disturbance)


def steady_trace(scenario: Scenario, result: LoopResult) -> dict:
    """Steady-window camera frames of the controlled stations with a measurement: t_s (F,),
    ref_mm (F, 2), meas_mm (F, 2)."""
    sel = (result.frame_t_mid_s >= scenario.settle_s) & np.all(
        np.isfinite(result.frame_z_measured_mm[:, list(CONTROLLED)]), axis=1
    )
    return {
        "t_s": result.frame_t_mid_s[sel],
        "ref_mm": result.frame_z_ref_mm[sel],
        "meas_mm": result.frame_z_measured_mm[sel][:, list(CONTROLLED)],
    }


def command_activity(u_deg: np.ndarray, t_s: np.ndarray, from_s: float, limit_deg: float
                     ) -> tuple[list[float], float]:
    """Per-channel RMS of the increment per sample (deg) and the share of samples at the
    limit |u| >= limit_deg (%, both channels), over the samples at t_s >= from_s; u_deg (K, 2),
    t_s (K,); samples without a command (NaN) left out."""
    du = np.diff(u_deg, axis=0)[t_s[1:] >= from_s]
    u = u_deg[t_s >= from_s]
    rms = [float(np.sqrt(np.mean(d[np.isfinite(d)] ** 2))) if np.isfinite(d).any()
           else float("nan") for d in du.T]
    ok = np.isfinite(u)
    at = float(100.0 * np.mean(np.abs(u[ok]) >= limit_deg - 1e-6)) if ok.any() else float("nan")
    return rms, at


def figures(scenario: Scenario, result: LoopResult, held: int = 0,
            servo_limit_deg: float = PlantParams.servo_limit_deg) -> CaseFigures:
    """W_b, L_b and RMS over the steady window, from the camera frames; the command activity
    of the controlled servos against the servo limit (deg; default the plant's)."""
    trace = steady_trace(scenario, result)
    t, ref, meas = trace["t_s"], trace["ref_mm"], trace["meas_mm"]
    w, lb, rms = [], [], []
    for c in range(2):
        m = backlash_metrics(ref[:, c], meas[:, c], scenario.omega_rad_s * t, scenario.amplitude_mm)
        w.append(m.W_b_mm)
        lb.append(m.L_b_mm)
        rms.append(rms_error(ref[:, c], meas[:, c]))
    steady = result.t_s >= scenario.settle_s
    u = result.u_deg[:, list(result.controlled_stations)]
    du, at = command_activity(u, result.t_s, scenario.settle_s, servo_limit_deg)
    du_run, at_run = command_activity(u, result.t_s, -np.inf, servo_limit_deg)
    return CaseFigures(
        controller=scenario.controller, omega=scenario.omega_rad_s, disturbed=scenario.disturbed,
        W_b_mm=float(np.mean(w)), L_b_mm=float(np.mean(lb)), rms_mm=float(np.mean(rms)),
        W_b_per_channel_mm=tuple(w), L_b_per_channel_mm=tuple(lb), rms_per_channel_mm=tuple(rms),
        mean_age_s=float(np.nanmean(result.age_s[steady & result.fresh])),
        max_age_s=float(np.nanmax(result.age_s[steady & result.fresh])),
        mean_processing_s=float(np.nanmean(result.frame_processing_s)),
        held_samples=int(held), seed=scenario.seed,
        du_rms_deg=float(np.mean(du)), du_rms_per_channel_deg=tuple(du), at_limit_pct=at,
        du_rms_run_deg=float(np.mean(du_run)), at_limit_run_pct=at_run,
    )
