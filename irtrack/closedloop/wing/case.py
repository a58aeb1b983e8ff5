"""One whole-wing case: a WingScenario and a controller in, figures and time series out.

``run_wing_case(scenario, params, ident, name)`` builds the controller by name
(wing.controllers), the sensor by the scenario's kind (factories.SENSORS: the measurement
model, or the cameras with irtrack's own calibration), the plant with the scenario's gust
(wing.scenario.GustPlant), and runs the loop of closedloop.loop on all twelve stations
(each driven by its own servo). The figures (``WingFigures``) are computed on the camera
frames the host measured over the steady window [settle_s, end), measurement against the
reference at the exposure midpoint, per station: RMS error (mm), then the mean over the
stations; the command activity of the twelve servos over the same window: increment RMS per
sample and the share of samples at a servo limit (cases.command_activity), total variation
(deg/s) and reversals per second (controller.metrics.command_rates), both averaged over the
servos; the share of samples the controller held; and the controller's step time on the
host (wall clock, measured around each step, reported and never fed back into the run).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from controller.metrics import command_rates
from irtrack.closedloop.experiments.cases import command_activity
from irtrack.closedloop.experiments.factories import SENSORS
from irtrack.closedloop.sim.loop import LoopConfig, LoopResult, one_blas_thread, run_loop
from irtrack.closedloop.wing.controllers import WING_CONTROLLERS
from irtrack.closedloop.wing.identify import WingIdentification
from irtrack.closedloop.wing.scenario import N_STATIONS, GustPlant, WingGust, WingScenario
from synthetic_data.plant import MorphingPlant, PlantParams

ALL_STATIONS = tuple(range(N_STATIONS))
GUST_SEED_OFFSET = 104_729  # the gust's turbulence drawn apart from the sensor's noise
DIVERGED_RMS_FACTOR = 1.0  # a run whose error RMS exceeds the reference amplitude diverged


@dataclass(frozen=True)
class WingFigures:
    """Figures of one whole-wing run (see the module docstring; mm, deg, s)."""

    controller: str
    shape: str
    disturbed: bool
    seed: int
    rms_mm: float
    rms_per_station_mm: tuple[float, ...]
    du_rms_deg: float
    at_limit_pct: float
    total_variation_deg_s: float
    reversals_per_s: float
    held_pct: float
    diverged: bool
    step_ms_p50: float
    step_ms_p99: float

    def as_dict(self) -> dict:
        return asdict(self)


class TimedController:
    """A controller whose step is timed on the host (perf_counter, s per step in step_s);
    everything else is the controller's."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.step_s: list[float] = []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def step(self, y, y_ref, ref_preview=None):
        t0 = time.perf_counter()
        u = self.inner.step(y, y_ref, ref_preview)
        self.step_s.append(time.perf_counter() - t0)
        return u


def wing_plant(scenario: WingScenario, params: PlantParams):
    """The plant of a run: MorphingPlant, with the gust's load when the scenario is disturbed."""
    plant = MorphingPlant(params)
    if scenario.disturbed:
        return GustPlant(plant, WingGust(scenario, scenario.seed + GUST_SEED_OFFSET))
    return plant


def run_wing_case(scenario: WingScenario, params: PlantParams, ident: WingIdentification,
                  controller: str, sensor=None, options: dict | None = None
                  ) -> tuple[WingFigures, LoopResult]:
    """Run one whole-wing case (see the module docstring); sensor: a ready one (default:
    built from the scenario); options: the controller factory's keyword options."""
    ctrl = TimedController(WING_CONTROLLERS[controller](params, ident, scenario.seed,
                                                        **(options or {})))
    sensor = sensor or SENSORS[scenario.sensor](scenario, params)
    cfg = LoopConfig(duration_s=scenario.total_s, seed=scenario.seed,
                     controlled_stations=ALL_STATIONS,
                     exposure_s=getattr(sensor, "exposure_s", LoopConfig.exposure_s),
                     frames="newest" if scenario.sensor == "vision" else "every")
    with one_blas_thread():
        result = run_loop(wing_plant(scenario, params), sensor, ctrl, scenario.reference, cfg)
    return wing_figures(scenario, controller, result, ctrl.step_s,
                        params.servo_limit_deg), result


def steady_error(scenario: WingScenario, result: LoopResult) -> tuple[np.ndarray, np.ndarray]:
    """t_s (F,) and measured - reference (F, 12) mm on the steady window's measured frames
    (NaN where a station was not measured)."""
    sel = (result.frame_t_mid_s >= scenario.settle_s) & np.isfinite(
        result.frame_processing_s)
    err = result.frame_z_measured_mm[sel] - result.frame_z_ref_mm[sel]
    return result.frame_t_mid_s[sel], err


def per_station_rms(err_mm: np.ndarray) -> np.ndarray:
    """(12,) RMS of each column of err (F, 12) over its finite samples, mm."""
    out = np.full(err_mm.shape[1], np.nan)
    for i, col in enumerate(err_mm.T):
        col = col[np.isfinite(col)]
        if col.size:
            out[i] = float(np.sqrt(np.mean(col**2)))
    return out


def wing_figures(scenario: WingScenario, controller: str, result: LoopResult,
                 step_s: list[float], servo_limit_deg: float) -> WingFigures:
    """The figures of one run (module docstring)."""
    _, err = steady_error(scenario, result)
    rms = per_station_rms(err)
    steady = result.t_s >= scenario.settle_s
    du, at = command_activity(result.u_deg, result.t_s, scenario.settle_s, servo_limit_deg)
    tv, rev = command_rates(result.u_deg[steady], 1.0 / result.timing["link_rate_hz"])
    step_ms = 1e3 * np.asarray(step_s) if step_s else np.full(1, np.nan)
    mean_rms = float(np.nanmean(rms)) if np.isfinite(rms).any() else float("nan")
    return WingFigures(
        controller=controller, shape=scenario.shape, disturbed=scenario.disturbed,
        seed=scenario.seed, rms_mm=mean_rms, rms_per_station_mm=tuple(rms.tolist()),
        du_rms_deg=float(np.mean(du)), at_limit_pct=at,
        total_variation_deg_s=float(np.nanmean(tv)), reversals_per_s=float(np.nanmean(rev)),
        held_pct=float(100.0 * np.mean(result.held[steady])),
        diverged=not (np.isfinite(mean_rms)
                      and mean_rms <= DIVERGED_RMS_FACTOR * scenario.amplitude_mm),
        step_ms_p50=float(np.percentile(step_ms, 50)),
        step_ms_p99=float(np.percentile(step_ms, 99)),
    )
