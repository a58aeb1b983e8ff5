"""Controllers and sensors by name, for scenarios and ``irtrack-run``.

Controllers (``CONTROLLERS``: name -> make(params: PlantParams, ident: Identification,
seed: int, **overrides)): a controller for module 2 that steps y (2 + extra,) mm, y_ref (2,)
mm -> u (2,) deg, given what was identified through the run's sensor (identification.py) and
the servo limits of the plant's data sheet (params):
ff (the static 2x2 map), imndi (recommended: receding-horizon IM-NDI), imndi-paper (literal
eq. 23 with the paper's safeguards), indi, pid. ``CONTROLLER_LABELS`` describes each.

Sensors (``SENSORS``: name -> factory(scenario, params) -> loop.Sensor): model (z + 0.05 mm
noise, 6 ms latency) and vision (the cameras: vision_sensor.VisionSensor);
``register_sensor`` adds one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Protocol

import numpy as np

from controller import (
    BacklashInverse,
    ControllerError,
    FeedForward,
    HorizonConfig,
    HorizonImndiController,
    ImndiConfig,
    ImndiController,
    IndiController,
    InputLimits,
    PidController,
)
from controller.play_inverse import PlayInverse
from irtrack.closedloop.experiments.identification import Identification
from irtrack.closedloop.sim.faults import FaultSchedule
from irtrack.closedloop.sim.loop import NEIGHBOURS, ModelSensor, Sensor
from irtrack.closedloop.sim.self_calibration import scenario_calibration
from irtrack.closedloop.sim.span_priority import SPAN_PRIORITY
from irtrack.closedloop.sim.vision_sensor import (
    LatencyModel,
    VisionSensor,
    VisionTiming,
    check_dark_cameras,
)
from irtrack.io.recording import Recorder
from synthetic_data.plant import PlantParams
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import default_layout, glued_layout

CONTROLLER_LABELS = {
    "ff": "FF (static 2x2 map from a static sweep measured through the sensor)",
    "imndi": "IM-NDI recommended: receding horizon H=8 on the online incremental model "
    "(N=10, gamma=0.9995, 3 s FF warm-up), neighbour stations as outputs, backlash inverse "
    "(width from a staircase measured through the sensor, switched when the next 4 planned "
    "increments reverse it by > 0.4 deg on 2 samples in a row, overdrive jump)",
    "imndi-paper": "IM-NDI paper (literal eq. 23, N=50, paper's safeguards)",
    "indi": "INDI (one-step, fixed effectiveness)",
    "pid": "PID (static decoupler, anti-windup)",
}


# make_imndi's options that only the play-state inverse (backlash_source "play") takes, with
# their defaults (off), in the signature's order
PLAY_ONLY_DEFAULTS = {"backlash_overdrive": 1.0, "backlash_overdrive_full_deg": 0.0,
                      "backlash_retreat_keep": 1.0, "backlash_still_mm": 0.0,
                      "backlash_still_deadband_deg": 0.0, "backlash_still_threshold_deg": None,
                      "backlash_still_error_mm": math.inf}


# -- controllers by name ------------------------------------------------------------------------
def make_ff(params: PlantParams, ident: Identification, seed: int) -> FeedForward:
    return _gated(FeedForward(ident.static_gain_mm_per_deg, ident.offset_mm))


def make_imndi(
    params: PlantParams, ident: Identification, seed: int, backlash_inverse: bool = True,
    backlash_scale: float = 1.0, backlash_threshold_deg: float = 0.4, backlash_lead_steps: int = 4,
    backlash_source: str = "plan", backlash_shaper: tuple = ((2.0, 0), (-1.0, 1)),
    neighbours: bool | int = True, backlash_confirm_steps: int = 2, law=None,
    du_max_deg: float | None = None, backlash_overdrive: float = 1.0,
    backlash_overdrive_full_deg: float = 0.0, backlash_retreat_keep: float = 1.0,
    backlash_still_mm: float = 0.0, backlash_still_deadband_deg: float = 0.0,
    backlash_still_threshold_deg: float | None = None, backlash_still_error_mm: float = math.inf,
    **overrides,
):
    """Recommended IM-NDI. The backlash inverse flips when the next 4 planned increments reverse
    the command by > 0.4 deg on 2 samples in a row (late enough that the output reaches the
    reference's extreme) with an overdrive pulse (2x the jump for one sample, then 1x) that
    crosses the play fast, so the output dwells briefly at the tip instead of turning back early
    (Table I's L_b).

    The persistence (``backlash_confirm_steps`` = 2 samples; 1 flips on the first) keeps the
    inverse from jumping across the play (~6 deg, twice that in the overdrive sample) and back
    on reversals that last one sample: those of the warm-up's 8 Hz excitation and those the
    disturbance puts in the plan. The plan is read one sample further ahead (4 increments) so
    that a confirmed reversal flips when a 3-increment, unconfirmed one would. (Model sensor,
    omega 3 rad/s, seeds 900-909: the command increment per 60 Hz sample has an RMS of about
    4 deg in the warm-up and under the disturbance, where flipping on the first sample gave
    about 7.)

    neighbours: the extra measured stations (True: modules 1 and 3's NEIGHBOURS, False: none,
    or their count, for a module of the whole wing). law: a ready horizon law in place of the
    single-module one (e.g. the whole wing's multivariable law), wrapped alike. du_max_deg:
    the law's increment per sample limited below the servos' rate (None: the servos' rate).
    backlash_source "play": controller.play_inverse.PlayInverse instead (the inverse on the
    estimated play state, reversals beyond backlash_threshold_deg, each crossing overshot by
    backlash_overdrive - 1 of the jump for one sample, in full from a law's increment of
    backlash_overdrive_full_deg beyond the threshold; a held sample keeps
    backlash_retreat_keep of the law's retreat from the play's output; where the previewed
    reference moves less than backlash_still_mm, a push must pass the play's output by
    backlash_still_deadband_deg and a reversal by backlash_still_threshold_deg; a lead,
    shaper or confirmation other than the defaults is refused: they do not apply to it, nor
    the overdrive, retreat_keep and still_* to the others)."""
    if backlash_source == "play" and (backlash_lead_steps, backlash_shaper,
                                      backlash_confirm_steps) != (4, ((2.0, 0), (-1.0, 1)), 2):
        raise ControllerError("backlash_lead_steps, backlash_shaper and backlash_confirm_steps"
                              " do not apply to backlash_source 'play': drop them")
    if backlash_source != "play" and (
            backlash_overdrive, backlash_overdrive_full_deg, backlash_retreat_keep,
            backlash_still_mm, backlash_still_deadband_deg, backlash_still_threshold_deg,
            backlash_still_error_mm) != tuple(PLAY_ONLY_DEFAULTS.values()):
        raise ControllerError("backlash_overdrive(_full_deg), backlash_retreat_keep and"
                              " backlash_still_* apply to backlash_source 'play' only (the others"
                              " shape theirs with backlash_shaper): drop them")
    if law is not None and (du_max_deg is not None or overrides):
        raise ControllerError("du_max_deg and the law's settings do not apply to a ready law:"
                              " set them on it")
    if law is None:
        ff = make_ff(params, ident, seed)
        cfg = replace(HorizonConfig(seed=seed), **overrides)
        law = HorizonImndiController(
            2, 2, cfg, limits=rate_limited(servo_limits(params), du_max_deg),
            warmup_policy=lambda y, r, prev: ff.command(r),
            extra_outputs=len(NEIGHBOURS) if neighbours is True else int(neighbours),
        )
    ctrl = _gated(law)
    if backlash_inverse and backlash_source == "play":
        return PlayInverse(ctrl, backlash_scale * ident.backlash_deg, backlash_threshold_deg,
                           backlash_overdrive, backlash_overdrive_full_deg,
                           backlash_retreat_keep, backlash_still_mm,
                           backlash_still_deadband_deg, backlash_still_threshold_deg,
                           backlash_still_error_mm)
    if backlash_inverse:
        return BacklashInverse(
            ctrl, backlash_scale * ident.backlash_deg, backlash_threshold_deg,
            backlash_lead_steps, backlash_source, backlash_shaper, backlash_confirm_steps,
        )
    return ctrl


def make_imndi_paper(params: PlantParams, ident: Identification, seed: int,
                     **overrides) -> ImndiController:
    cfg = replace(ImndiConfig(seed=seed), **overrides)
    return _gated(ImndiController(2, 2, cfg, limits=servo_limits(params)))


def make_indi(params: PlantParams, ident: Identification, seed: int,
              factor: float = 0.3) -> IndiController:
    return _gated(IndiController(factor * ident.static_gain_mm_per_deg,
                                 limits=servo_limits(params)))


def make_pid(params: PlantParams, ident: Identification, seed: int) -> PidController:
    k = ident.static_gain_mm_per_deg
    return _gated(PidController(np.linalg.inv(k), kp=1.0, ki=8.0, kd=0.0,
                                limits=servo_limits(params)))


MEASUREMENT_LIMIT_MM = 50.0  # the trailing edge moves a few mm: beyond 50 mm is no measurement


def _gated(ctrl):
    """The controller with its measurement gate at MEASUREMENT_LIMIT_MM (controller.base)."""
    ctrl.measurement_limit_mm = MEASUREMENT_LIMIT_MM
    return ctrl


def servo_limits(params: PlantParams) -> InputLimits:
    """The servos' range and their rate per 60 Hz sample, from the plant's data sheet."""
    return InputLimits(-params.servo_limit_deg, params.servo_limit_deg,
                       params.servo_rate_limit_deg_s / 60.0)


def rate_limited(limits: InputLimits, du_max_deg: float | None) -> InputLimits:
    """limits with the increment per sample lowered to du_max_deg (None: as they are);
    ControllerError unless 0 < du_max_deg <= limits.du_max_deg."""
    if du_max_deg is None:
        return limits
    if not 0.0 < du_max_deg <= limits.du_max_deg:
        raise ControllerError(f"du_max_deg must be in (0, {limits.du_max_deg:g}] (the servos' "
                              f"rate per sample), found {du_max_deg}")
    return replace(limits, du_max_deg=float(du_max_deg))


CONTROLLERS: dict[str, Callable] = {
    "ff": make_ff,
    "imndi": make_imndi,
    "imndi-paper": make_imndi_paper,
    "indi": make_indi,
    "pid": make_pid,
}


# -- sensors by name ----------------------------------------------------------------------------
class SensorSettings(Protocol):
    """What a sensor factory reads from a scenario (scenario.Scenario has these fields).

    seed: the run's draws (renderer noise, latency); setup: the set-up's seed (the rig's
    calibration and the LEDs as glued); calibration: "" = irtrack's own from wand frames,
    "true" = the true rig, else a file; latency_model: "paper", "fixed:MS" or "measured".
    """

    seed: int
    setup: int
    render: str
    calibration: str
    latency_model: str
    dark_camera: str
    dark_at_s: float
    faults: tuple[str, ...]


SensorFactory = Callable[[SensorSettings, PlantParams], Sensor]


def fault_schedule(scenario: SensorSettings) -> FaultSchedule:
    """The scenario's faults, seeded by its seed (none for a set-up without the field)."""
    return FaultSchedule(getattr(scenario, "faults", ()), scenario.seed)


def make_model_sensor(scenario: SensorSettings, params: PlantParams) -> ModelSensor:
    """The measurement model (its noise seeded apart from the loop's)."""
    return ModelSensor(seed=scenario.seed + 7919, faults=fault_schedule(scenario))


def make_vision_sensor(scenario: SensorSettings, recorder: Recorder | None = None,
                       span_priority: int | None = SPAN_PRIORITY) -> VisionSensor:
    """A VisionSensor for the scenario: the default rig renders the wing as built (its LEDs
    glued within 0.3 mm of the nominal layout, seeded by the set-up); the tracker knows the
    nominal layout and the calibration of self_calibration.scenario_calibration (irtrack's
    own from wand frames unless the scenario names a file or the true rig); the z baseline
    is captured from the unmorphed wing before the run. span_priority: the SCHED_FIFO
    priority of the host's timed span (None: the thread's own; see VisionSensor)."""
    true_rig = default_rig()
    dark = {scenario.dark_camera: float(scenario.dark_at_s)} if scenario.dark_camera else {}
    check_dark_cameras(dark, true_rig)
    timing = VisionTiming(latency=LatencyModel.parse(scenario.latency_model))
    setup = int(getattr(scenario, "setup", scenario.seed))
    calibration, info = scenario_calibration(scenario.calibration, true_rig, setup)
    layout = default_layout()
    return VisionSensor(true_rig, calibration, layout=layout,
                        scene_layout=glued_layout(layout, setup), render=scenario.render,
                        timing=timing, dark_cameras=dark, recorder=recorder,
                        seed=scenario.seed, calibration_info=info.as_dict(),
                        faults=fault_schedule(scenario), span_priority=span_priority)


SENSORS: dict[str, SensorFactory] = {
    "model": make_model_sensor,
    "vision": lambda scenario, params: make_vision_sensor(scenario),
}


def register_sensor(name: str, factory: SensorFactory) -> None:
    """Make a sensor available to scenarios and ``irtrack-run --sensor name``."""
    SENSORS[name] = factory
