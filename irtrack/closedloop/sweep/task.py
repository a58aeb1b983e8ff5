"""One run of a campaign as a pure task: ``run_task(campaign, index) -> row``.

The row (``COLUMNS``, one Parquet row) holds the run's identity (index, key, cell, plant,
campaign, fingerprint), every setting (controller and its options, omega, disturbance,
sensor, seeds, plant and sensor parameters) and its figures over the steady window
(cases.figures: RMS, W_b, L_b mean and per channel in mm; measurement age in s; held
samples; share of saturated commands; the identified static gain and backlash; the online
model's final |G11|): ``columns(campaign)``. A campaign with a fault axis runs
fault_campaign.run_fault instead and has that campaign's figures (fault_rows); a whole-wing
campaign (a shape axis) runs the whole wing (wing_rows). Nothing in a
row depends on where or when it ran: the same (campaign, index) gives the same row on any
worker, retried or duplicated (floats bit for bit, on workers with single-threaded BLAS,
which Dask's nannies set up).

Identification (the FF map and the backlash width, identification.identify through a sensor
of the run's kind and set-up seed) is cached per worker process, keyed by everything it
depends on, as one experiment identifies once before its runs.
"""

from __future__ import annotations

import json
import math

import numpy as np

from irtrack.closedloop.experiments import fault_campaign
from irtrack.closedloop.experiments.cases import figures, identification_for, run_with
from irtrack.closedloop.experiments.factories import CONTROLLERS, SENSORS
from irtrack.closedloop.experiments.identification import Identification, identify
from irtrack.closedloop.sim.loop import CONTROLLED
from irtrack.closedloop.sweep import fault_rows, wing_rows
from irtrack.closedloop.sweep.build import SensorSettings, plant_and_sensor, plant_columns
from irtrack.closedloop.sweep.campaign import NO_FAULT, Campaign, Run
from synthetic_data.plant import PlantParams

# (name, kind): kind in str | int | float | bool, "?" = may be null
IDENTITY = [("index", "int"), ("key", "str"), ("cell", "str"), ("plant", "str"),
            ("campaign", "str"), ("controller", "str"), ("factory", "str"),
            ("controller_options", "str"), ("omega_rad_s", "float"), ("disturbed", "bool"),
            ("sensor", "str"), ("seed", "int"), ("setup_seed", "int"), ("replicate", "int"),
            ("plant_draw", "int")]
PLANT = [(n, "float") for n in (
    "backlash_deg", "backlash_ch3_deg", "backlash_ch4_deg", "servo_natural_frequency_hz",
    "servo_damping", "servo_rate_limit_deg_s", "servo_limit_deg", "servo_deadband_deg",
    "gain_mm_per_deg", "coupling", "stiffening", "mode_frequency_hz", "mode_damping",
    "neighbour_coupling", "neighbour_coupling_far", "delay_ms", "noise_mm")]
METRICS = [(n, "float") for n in (
    "rms_mm", "W_b_mm", "L_b_mm", "rms_ch3_mm", "rms_ch4_mm", "W_b_ch3_mm", "W_b_ch4_mm",
    "L_b_ch3_mm", "L_b_ch4_mm", "mean_age_s", "max_age_s", "saturated_share",
    "ident_gain_mm_per_deg", "ident_backlash_deg", "g11_final_mm_per_deg")] + [
    ("held_samples", "int")]
COLUMNS = IDENTITY + PLANT + METRICS
FIGURES = [n for n, _ in METRICS]
FAULT_COLUMNS = IDENTITY + fault_rows.IDENTITY + PLANT + fault_rows.METRICS
WING_COLUMNS = IDENTITY + wing_rows.SHAPE + PLANT + wing_rows.METRICS


def columns(campaign: Campaign) -> list[tuple[str, str]]:
    """(name, kind) of the row of a run of this campaign, in order."""
    if campaign.is_wing:
        return WING_COLUMNS
    return FAULT_COLUMNS if campaign.has_faults else COLUMNS


def figures_of(campaign: Campaign) -> list[str]:
    """The columns a run measures (compared when a row is run again)."""
    if campaign.is_wing:
        return [n for n, _ in wing_rows.METRICS]
    return [n for n, _ in (fault_rows.METRICS if campaign.has_faults else METRICS)]


_IDENTIFIED: dict[tuple, Identification] = {}


def identification(run: Run, params: PlantParams, settings: SensorSettings,
                   scenario) -> Identification:
    """What the controllers of this run are given (cached per worker; see module doc)."""
    if run.sensor != "model":
        return identification_for(scenario, params)
    key = (params, settings, run.setup_seed)
    if key not in _IDENTIFIED:
        _IDENTIFIED[key] = identify(params, settings.sensor(run.setup_seed), "model")
    return _IDENTIFIED[key]


def run_task(campaign: Campaign, index: int) -> dict:
    """The row of run ``index`` of ``campaign`` (see the module docstring)."""
    run = campaign.run(index)
    params, settings = plant_and_sensor(dict(run.parameters))
    scenario = campaign.scenario(run)
    if campaign.has_faults:
        return _fault_row(campaign, run, params, scenario)
    if campaign.is_wing:
        row = wing_rows.wing_row(run, scenario, params, _identity(campaign, run),
                                 plant_columns(params, None))
        return {name: _typed(row[name], kind) for name, kind in WING_COLUMNS}
    ident = identification(run, params, settings, scenario)
    ctrl = CONTROLLERS[run.factory](params, ident, scenario.seed, **dict(run.options))
    sensor = (settings.sensor(scenario.seed) if run.sensor == "model"
              else SENSORS[run.sensor](scenario, params))
    result = run_with(scenario, params, ctrl, sensor)
    fig = figures(scenario, result, getattr(ctrl, "n_held", 0))
    steady = result.t_s >= scenario.settle_s
    u = result.u_deg[steady][:, list(CONTROLLED)]
    row = {
        **_identity(campaign, run),
        **plant_columns(params, settings if run.sensor == "model" else None),
        "rms_mm": fig.rms_mm, "W_b_mm": fig.W_b_mm, "L_b_mm": fig.L_b_mm,
        "mean_age_s": fig.mean_age_s, "max_age_s": fig.max_age_s,
        "saturated_share": float(np.mean(np.abs(u) >= params.servo_limit_deg - 1e-6)),
        "ident_gain_mm_per_deg": float(np.mean(np.diag(ident.static_gain_mm_per_deg))),
        "ident_backlash_deg": float(np.mean(ident.backlash_deg)),
        "g11_final_mm_per_deg": _final_g11(ctrl), "held_samples": int(fig.held_samples),
    }
    for c, ch in enumerate(("ch3", "ch4")):
        row[f"rms_{ch}_mm"] = fig.rms_per_channel_mm[c]
        row[f"W_b_{ch}_mm"] = fig.W_b_per_channel_mm[c]
        row[f"L_b_{ch}_mm"] = fig.L_b_per_channel_mm[c]
    return {name: _typed(row[name], kind) for name, kind in COLUMNS}


def _identity(campaign: Campaign, run: Run) -> dict:
    return {
        "index": run.index, "key": run.key, "cell": run.cell, "plant": run.plant,
        "campaign": campaign.name, "controller": run.controller, "factory": run.factory,
        "controller_options": json.dumps(dict(run.options), sort_keys=True),
        "omega_rad_s": run.omega_rad_s, "disturbed": run.disturbed, "sensor": run.sensor,
        "seed": run.seed, "setup_seed": run.setup_seed, "replicate": run.replicate,
        "plant_draw": run.draw}


def _fault_row(campaign: Campaign, run: Run, params: PlantParams, scenario) -> dict:
    """The row of a run of a fault axis: fault_campaign.run_fault's figures (fault_rows)."""
    measured = fault_campaign.run_fault(scenario, params, run.fault, dict(run.options))
    row = {**_identity(campaign, run), "fault": run.fault or NO_FAULT,
           **plant_columns(params, None), **measured}
    return {name: _typed(row[name], kind) for name, kind in FAULT_COLUMNS}


def _final_g11(ctrl) -> float:
    """Mean |diag G11| (mm/deg) of the controller's online model at the end, NaN without one."""
    inner = getattr(ctrl, "inner", ctrl)
    model = getattr(inner, "model", None)
    if model is None:
        return math.nan
    return float(np.mean(np.abs(np.diag(model.G[:2, :2]))))


def _typed(value, kind: str):
    if kind.endswith("?"):
        return None if value is None else _typed(value, kind[:-1])
    if kind == "float":
        return float(value)
    if kind == "int":
        return int(value)
    if kind == "bool":
        return bool(value)
    return str(value)
