"""The built-in fault campaign: the nominal case and each fault, vision in the loop.

``campaign_faults(scenario)`` lists the faults of the campaign for a scenario, each starting 2 s
into the steady window (8 s in the default scenario): every kind of closedloop.faults, the dead
LED twice (a trailing-edge LED of a neighbour station, whose z the controller also measures,
and a wing-box one); the intermittent kinds (drawn per frame or packet) as episodes of
INTERMITTENT_S, the others with their kinds' durations (a dead LED and a bumped camera to the
end of the run).
``run_campaign(base, params)`` runs the nominal case and every fault on the same seed (forked
worker processes; calibration and identification made once, before), and gives one row per
fault (``FaultRow``): the RMS tracking error of the true trailing edge against the reference over
the steady window (mm; the measurement is what a fault corrupts, so the truth is the judge),
its degradation against the nominal run (%), the largest servo command and command step (deg)
against the servo limit and the controller's bound on a step (its rate limit, plus the backlash
inverse's deliberate jump across the play), the share of markers labeled, and for a fault that
must be detected (a bumped camera) whether and how soon after it started the host reported it
(s).
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from dataclasses import asdict, dataclass, replace

import numpy as np
from tqdm import tqdm

from controller.errors import ControllerError
from irtrack.closedloop.cases import figures, identification_for, run_with
from irtrack.closedloop.factories import CONTROLLERS, make_vision_sensor
from irtrack.closedloop.faults import INTERMITTENT, parse_fault
from irtrack.closedloop.loop import CONTROLLED
from irtrack.closedloop.runner import warm_up_plant
from irtrack.closedloop.scenario import Scenario
from irtrack.errors import ConfigError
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


def true_rms_mm(scenario: Scenario, result) -> float:
    """RMS of the true z of the controlled stations against the reference at the link ticks
    of the steady window [mm], mean of the two channels."""
    sel = result.t_s >= scenario.settle_s
    err = result.z_true_mm[sel][:, list(CONTROLLED)] - result.z_ref_mm[sel]
    return float(np.mean(np.sqrt(np.mean(err**2, axis=0))))


def _run_one(job) -> dict:
    """One case of the campaign -> its figures (or the error that ended it). The loop is run
    as run_vision_case does; the campaign's figures do not need a measured steady cycle (a
    fault may leave the controlled stations unmeasured: measured_rms_mm is then NaN)."""
    scenario, params = job
    try:
        sensor = make_vision_sensor(scenario)
        warm_up_plant(params)
        ident = identification_for(scenario, params)
        ctrl = CONTROLLERS[scenario.controller](params, ident, scenario.seed)
        result = run_with(scenario, params, ctrl, sensor)
    except Exception as exc:  # a crash is a result of the campaign, reported as such
        return {"crashed": True, "error": f"{type(exc).__name__}: {exc}",
                "trace": traceback.format_exc(limit=3)}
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


def _row(spec: str, run: dict, nominal: dict, scenario: Scenario, params: PlantParams,
         rate_limit_deg: float) -> FaultRow:
    fault = parse_fault(spec)
    nan = float("nan")
    detected = delay = None
    if fault.name in DETECTED and not run["crashed"]:
        hits = [e for e in run["camera_events"] if e["camera"] == fault.param
                and e["reported_s"] >= fault.start_s]
        detected = bool(hits)
        delay = float(hits[0]["reported_s"] - fault.start_s) if hits else None
    elif fault.name in DETECTED:
        detected = False
    rms = run.get("rms_mm", nan)
    nominal_rms = nominal.get("rms_mm", nan)
    return FaultRow(
        name=spec, transient=fault.transient(scenario.total_s), crashed=run["crashed"],
        rms_mm=rms, nominal_rms_mm=nominal_rms,
        degradation_pct=float(100.0 * (rms - nominal_rms) / nominal_rms),
        max_abs_command_deg=run.get("max_abs_command_deg", nan),
        command_limit_deg=float(params.servo_limit_deg),
        max_command_step_deg=run.get("max_command_step_deg", nan),
        command_step_limit_deg=run.get("command_step_limit_deg", rate_limit_deg),
        labeled_share=run.get("labeled_share", nan),
        detected=detected, detect_delay_s=delay, measured_rms_mm=run.get("measured_rms_mm", nan),
        held_samples=run.get("held_samples", 0), error=run.get("error"),
    )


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
    jobs = [(base, params)] + [(replace(base, faults=base.faults + (s,)), params) for s in specs]
    n = processes if processes is not None else min(len(jobs), mp.cpu_count() or 1)
    bar = tqdm(total=len(jobs), desc="faults", unit="run", disable=not progress)
    runs = []
    if n <= 1:
        for job in jobs:
            runs.append(_run_one(job))
            bar.update()
    else:
        with mp.get_context("fork").Pool(n) as pool:
            for r in pool.imap(_run_one, jobs):
                runs.append(r)
                bar.update()
    bar.close()
    nominal = runs[0]
    if nominal["crashed"]:
        raise ConfigError(f"the nominal run of the fault campaign failed: {nominal['error']}")
    rate = params.servo_rate_limit_deg_s / 60.0
    rows = [_row(s, r, nominal, base, params, rate).as_dict()
            for s, r in zip(specs, runs[1:], strict=True)]
    return {
        "goals_missed": goals_missed(rows),
        "nominal": {k: v for k, v in nominal.items() if k != "camera_events"},
        "faults": rows,
        "rms_basis": "true trailing edge (stations 3, 4) vs the reference, steady window",
        "goals": {"transient_degradation_pct": TRANSIENT_GOAL_PCT,
                  "detect_delay_s": DETECT_GOAL_S},
        "scenario": {"controller": base.controller, "omega_rad_s": base.omega_rad_s,
                     "seed": base.seed, "duration_s": base.total_s, "settle_s": base.settle_s,
                     "disturbed": base.disturbed},
    }


def goals_missed(rows: list[dict]) -> list[str]:
    """The campaign's goals a row misses: a crash, a command beyond the servo limit or a step
    beyond the controller's bound, a transient fault costing more than TRANSIENT_GOAL_PCT of
    RMS, a fault that must be detected not reported within DETECT_GOAL_S."""
    out = []
    for r in rows:
        if r["crashed"]:
            out.append(f"{r['name']} crashed")
            continue
        if r["max_abs_command_deg"] > r["command_limit_deg"] + 1e-9:
            out.append(f"{r['name']} commanded {r['max_abs_command_deg']:.2f} deg")
        if r["max_command_step_deg"] > r["command_step_limit_deg"] + 1e-9:
            out.append(f"{r['name']} stepped the command {r['max_command_step_deg']:.2f} deg")
        if r["transient"] and r["degradation_pct"] > TRANSIENT_GOAL_PCT:
            out.append(f"{r['name']} costs {r['degradation_pct']:.1f} % RMS")
        if r["detected"] is False or (r["detected"] and r["detect_delay_s"] > DETECT_GOAL_S):
            out.append(f"{r['name']} not detected within {DETECT_GOAL_S:g} s")
    return out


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
