"""The built-in fault campaign: the nominal case and each fault, vision in the loop.

``campaign_faults(scenario)`` lists the faults of the campaign for a scenario, each starting 2 s
into the steady window (8 s in the default scenario): every kind of sim.faults, the dead
LED twice (a trailing-edge LED of a neighbour station, whose z the controller also measures,
and a wing-box one); the intermittent kinds (drawn per frame or packet) as episodes of
INTERMITTENT_S, the others with their kinds' durations (a dead LED and a bumped camera to the
end of the run).
``run_fault(base, params, spec)`` is one run of the campaign: base with the fault spec (None: the
nominal run) -> every figure of its row (``RUN_FIELDS``) but those measured against the nominal
run: the RMS tracking error of the true trailing edge against the reference over the steady
window (mm; the measurement is what a fault corrupts, so the truth is the judge), the largest
servo command and command step (deg) against the servo limit and the controller's bound on a
step (its rate limit, plus the backlash inverse's deliberate jump across the play), the share of
markers labeled, and for a fault that must be detected (a bumped camera) whether and how soon
after it started the host reported it (s). A run that raises is a result (crashed, its error).
``fault_row(run, nominal_rms_mm)`` adds the degradation against the nominal run of the same seed
(%): one ``FaultRow``. ``run_campaign(base, params)`` runs the nominal case and every fault on the
same seed (grid.map_runs: forked worker processes; calibration and identification made once,
before) and gives one row per fault; the sweep campaign ``faults`` (irtrack-sweep) runs the same
run_fault per seed as its tasks.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from controller.errors import ControllerError
from irtrack.closedloop.experiments.cases import figures, identification_for, run_with
from irtrack.closedloop.experiments.factories import CONTROLLERS, make_vision_sensor
from irtrack.closedloop.experiments.grid import map_runs
from irtrack.closedloop.experiments.runner import warm_up_plant
from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.closedloop.sim.faults import INTERMITTENT, parse_fault
from irtrack.closedloop.sim.loop import CONTROLLED
from irtrack.records.errors import ConfigError
from synthetic_data.plant import PlantParams

CAMPAIGN = ("camera-dark:cam1", "cameras-dark", "occlusion", "led-dead:te05", "led-dead:box_tip",
            "ghosts", "camera-bumped:cam2", "frame-drop:cam3", "processing-spike", "link-loss",
            "link-burst", "measurement-nan")
DETECTED = ("camera-bumped",)  # faults the host must notice and report
INTERMITTENT_S = 4.0  # length of the campaign's episodes of occlusion, ghosts, drops, loss
TRANSIENT_GOAL_PCT = 20.0
DETECT_GOAL_S = 1.0


def campaign_faults(scenario: Scenario, names=None) -> list[str]:
    """The campaign's fault specs for this scenario; names: a subset of CAMPAIGN entries (or of
    their kinds, e.g. 'led-dead' for both dead LEDs), default all."""
    chosen = list(CAMPAIGN)
    if names is not None:
        unknown = [n for n in names if not any(c == n or c.split(":")[0] == n for c in CAMPAIGN)]
        if unknown:
            raise ConfigError(f"--faults {','.join(names)}: unknown {unknown}; expected 'all' or"
                              f" names from {', '.join(CAMPAIGN)}")
        chosen = [c for c in CAMPAIGN if c in names or c.split(":")[0] in names]
    out = []
    for c in chosen:
        length = f"+{INTERMITTENT_S:g}" if c.split(":")[0] in INTERMITTENT else ""
        out.append(f"{c}@{scenario.settle_s + 2.0:g}{length}")
    return out


@dataclass(frozen=True)
class FaultRow:
    """One run of the campaign (JSON: one entry of "faults"). Units: mm, deg, s, %."""

    name: str
    transient: bool
    crashed: bool
    rms_mm: float
    nominal_rms_mm: float
    degradation_pct: float
    max_abs_command_deg: float
    command_limit_deg: float
    max_command_step_deg: float
    command_step_limit_deg: float
    labeled_share: float
    detected: bool | None
    detect_delay_s: float | None
    measured_rms_mm: float = float("nan")
    held_samples: int = 0
    error: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)


NOMINAL = "nominal"  # the name of the nominal run
RELATIVE = ("nominal_rms_mm", "degradation_pct")  # the fields measured against the nominal run
RUN_FIELDS = tuple(f.name for f in fields(FaultRow) if f.name not in RELATIVE)


def degradation_pct(rms_mm: float, nominal_rms_mm: float) -> float:
    """100 (rms - nominal) / nominal [%]; NaN when either is missing (a crash)."""
    if not (math.isfinite(rms_mm) and math.isfinite(nominal_rms_mm) and nominal_rms_mm > 0):
        return math.nan
    return float(100.0 * (rms_mm - nominal_rms_mm) / nominal_rms_mm)


def true_rms_mm(scenario: Scenario, result) -> float:
    """RMS of the true z of the controlled stations against the reference at the link ticks
    of the steady window [mm], mean of the two channels."""
    sel = result.t_s >= scenario.settle_s
    err = result.z_true_mm[sel][:, list(CONTROLLED)] - result.z_ref_mm[sel]
    return float(np.mean(np.sqrt(np.mean(err**2, axis=0))))


def run_fault(base: Scenario, params: PlantParams, spec: str | None = None,
              options: dict | None = None) -> dict:
    """One run of the campaign: base (vision) with the fault spec added (None: the nominal
    run), its controller built with options -> {RUN_FIELDS: value} (see the module doc)."""
    scenario = base if spec is None else replace(base, faults=base.faults + (spec,))
    raw = _run_one(scenario, params, options or {})
    return _judge(spec, raw, base, params, params.servo_rate_limit_deg_s / 60.0)


def fault_row(run: dict, nominal_rms_mm: float) -> FaultRow:
    """A run_fault result with its degradation against the nominal run's RMS."""
    return FaultRow(**run, nominal_rms_mm=nominal_rms_mm,
                    degradation_pct=degradation_pct(run["rms_mm"], nominal_rms_mm))


def _run_one(scenario: Scenario, params: PlantParams, options: dict) -> dict:
    """One case of the campaign -> its raw figures (or the error that ended it). The loop is
    run as run_vision_case does; the campaign's figures do not need a measured steady cycle (a
    fault may leave the controlled stations unmeasured: measured_rms_mm is then NaN)."""
    try:
        sensor = make_vision_sensor(scenario)
        warm_up_plant(params)
        ident = identification_for(scenario, params)
        ctrl = CONTROLLERS[scenario.controller](params, ident, scenario.seed, **options)
        result = run_with(scenario, params, ctrl, sensor)
    except Exception as exc:  # a crash is a result of the campaign, reported as such
        return {"crashed": True, "error": f"{type(exc).__name__}: {exc}"}
    try:
        measured = figures(scenario, result).rms_mm
    except ControllerError:  # no full measured cycle in the steady window
        measured = float("nan")
    u = result.u_deg[:, list(CONTROLLED)]
    return {
        "crashed": False, "rms_mm": true_rms_mm(scenario, result), "measured_rms_mm": measured,
        "max_abs_command_deg": float(np.nanmax(np.abs(u))),
        "max_command_step_deg": float(np.nanmax(np.abs(np.diff(u, axis=0)))),
        "labeled_share": float(np.mean(sensor.labeled_fraction)),
        "held_samples": int(getattr(ctrl, "n_held", 0)),
        # the controller's bound on its command's change per sample: the rate limit, plus the
        # backlash inverse's deliberate jump across the play where there is one
        "command_step_limit_deg": float(getattr(ctrl, "max_step_deg", ctrl.limits.du_max_deg)),
        "camera_events": list(sensor.camera_events),
    }


def _judge(spec: str | None, run: dict, scenario: Scenario, params: PlantParams,
           rate_limit_deg: float) -> dict:
    """{RUN_FIELDS: value} of a raw run of fault spec (None: nominal) on scenario."""
    nan = float("nan")
    detected = delay = None
    transient = False
    if spec is not None:
        fault = parse_fault(spec)
        transient = fault.transient(scenario.total_s)
        if fault.name in DETECTED and not run["crashed"]:
            hits = [e for e in run["camera_events"] if e["camera"] == fault.param
                    and e["reported_s"] >= fault.start_s]
            detected = bool(hits)
            delay = float(hits[0]["reported_s"] - fault.start_s) if hits else None
        elif fault.name in DETECTED:
            detected = False
    return {
        "name": NOMINAL if spec is None else spec, "transient": transient,
        "crashed": run["crashed"], "rms_mm": run.get("rms_mm", nan),
        "max_abs_command_deg": run.get("max_abs_command_deg", nan),
        "command_limit_deg": float(params.servo_limit_deg),
        "max_command_step_deg": run.get("max_command_step_deg", nan),
        "command_step_limit_deg": run.get("command_step_limit_deg", rate_limit_deg),
        "labeled_share": run.get("labeled_share", nan),
        "detected": detected, "detect_delay_s": delay,
        "measured_rms_mm": run.get("measured_rms_mm", nan),
        "held_samples": run.get("held_samples", 0), "error": run.get("error"),
    }


def _row(spec: str, run: dict, nominal: dict, scenario: Scenario, params: PlantParams,
         rate_limit_deg: float) -> FaultRow:
    """The FaultRow of a raw run of spec against a raw nominal run."""
    judged = _judge(spec, run, scenario, params, rate_limit_deg)
    return fault_row(judged, nominal.get("rms_mm", float("nan")))


def _run_job(job: tuple) -> dict:
    return run_fault(*job)


def run_campaign(base: Scenario, params: PlantParams | None = None, names=None,
                 processes: int | None = None, progress: bool = True) -> dict:
    """The nominal run and every fault of the campaign on base (sensor vision, same seed).
    Returns {"nominal": {...}, "faults": [FaultRow dicts], "scenario": {...}}."""
    if base.sensor != "vision":
        raise ConfigError(f"the fault campaign runs vision in the loop, found sensor"
                          f" {base.sensor!r}; use --sensor vision")
    params = params or PlantParams.from_toml()
    specs = campaign_faults(base, names)
    identification_for(base, params)  # calibration and identification before the workers fork
    jobs = [(base, params, s) for s in [None, *specs]]
    nominal, *runs = map_runs(_run_job, jobs, processes, progress, "faults")
    if nominal["crashed"]:
        raise ConfigError(f"the nominal run of the fault campaign failed: {nominal['error']}")
    rows = [fault_row(r, nominal["rms_mm"]).as_dict() for r in runs]
    return {
        "goals_missed": goals_missed(rows),
        "nominal": nominal,
        "faults": rows,
        "rms_basis": "true trailing edge (stations 3, 4) vs the reference, steady window",
        "goals": {"transient_degradation_pct": TRANSIENT_GOAL_PCT,
                  "detect_delay_s": DETECT_GOAL_S},
        "scenario": {"controller": base.controller, "omega_rad_s": base.omega_rad_s,
                     "seed": base.seed, "duration_s": base.total_s, "settle_s": base.settle_s,
                     "disturbed": base.disturbed},
    }


GOALS = {  # goal -> what missing it means
    "crash": "crashed",
    "command": "commanded beyond the servo limit",
    "step": "stepped the command beyond the controller's bound",
    "transient": f"a transient fault costing more than {TRANSIENT_GOAL_PCT:g} % RMS",
    "detect": f"not detected within {DETECT_GOAL_S:g} s",
}


def missed_goals(r: dict) -> list[tuple[str, str]]:
    """(goal of GOALS, message) for each goal a row misses: a crash, a command beyond the servo
    limit or a step beyond the controller's bound, a transient fault costing more than
    TRANSIENT_GOAL_PCT of RMS, a fault that must be detected not reported within
    DETECT_GOAL_S."""
    if r["crashed"]:
        return [("crash", f"{r['name']} crashed")]
    out = []
    if r["max_abs_command_deg"] > r["command_limit_deg"] + 1e-9:
        out.append(("command", f"{r['name']} commanded {r['max_abs_command_deg']:.2f} deg"))
    if r["max_command_step_deg"] > r["command_step_limit_deg"] + 1e-9:
        out.append(("step", f"{r['name']} stepped the command "
                            f"{r['max_command_step_deg']:.2f} deg"))
    if r["transient"] and r["degradation_pct"] > TRANSIENT_GOAL_PCT:
        out.append(("transient", f"{r['name']} costs {r['degradation_pct']:.1f} % RMS"))
    if r["detected"] is False or (r["detected"] and r["detect_delay_s"] > DETECT_GOAL_S):
        out.append(("detect", f"{r['name']} not detected within {DETECT_GOAL_S:g} s"))
    return out


def goals_missed(rows: list[dict]) -> list[str]:
    """The messages of every goal the rows miss (missed_goals), in row order."""
    return [message for r in rows for _, message in missed_goals(r)]


def format_table(doc: dict) -> str:
    """The campaign as a printed table."""
    head = (f"{'fault':<24} {'trans':>5} {'RMS mm':>7} {'degr %':>7} {'|u| max':>7} "
            f"{'du max':>6} {'labeled':>7} {'detected':>9}")
    lines = [f"nominal RMS {doc['faults'][0]['nominal_rms_mm']:.4f} mm "
             f"({doc['rms_basis']}); limits |u| <= {doc['faults'][0]['command_limit_deg']:g} deg,"
             f" du <= {doc['faults'][0]['command_step_limit_deg']:.2f} deg/sample (rate limit"
             " + the backlash inverse's jump)", head]
    for r in doc["faults"]:
        if r["crashed"]:
            lines.append(f"{r['name']:<24} CRASHED: {r['error']}")
            continue
        det = "" if r["detected"] is None else (
            f"{r['detect_delay_s']:.3f} s" if r["detected"] else "NO")
        lines.append(f"{r['name']:<24} {'yes' if r['transient'] else 'no':>5} {r['rms_mm']:7.4f}"
                     f" {r['degradation_pct']:7.1f} {r['max_abs_command_deg']:7.2f}"
                     f" {r['max_command_step_deg']:6.2f} {100 * r['labeled_share']:6.1f}%"
                     f" {det:>9}")
    missed = goals_missed(doc["faults"])
    lines.append("goals (no crash, |u| within the limit, transient faults <= "
                 f"{TRANSIENT_GOAL_PCT:g} % RMS, a bumped camera found within {DETECT_GOAL_S:g} s):"
                 + (" all met" if not missed else " MISSED: " + "; ".join(missed)))
    return "\n".join(lines)
