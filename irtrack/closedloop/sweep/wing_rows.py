"""A whole-wing campaign's rows and report (campaigns with a shape axis: sweep.wing_axes).

``wing_row(run, scenario, params, identity, plant)``: one run of ``irtrack-run --whole-wing``
(wing.case.run_wing_case on the run's WingScenario, its controller's factory and the
options of its [controllers.NAME] variant, identified once per plant and set-up:
wing.identify) as a row of ``WING_COLUMNS``: the identity columns, the shape, the plant's, and
the run's figures over the steady window (wing.case.WingFigures: mean and per-station RMS,
command activity, held share, diverged) without the host step time (a wall-clock timing,
never in a row: the same run gives the same row anywhere). ``summarise(rows)`` is the whole-wing
table (wing.table.aggregate_wing: means and 95 % intervals over seeds, the improvement over FF
paired by seed) and ``render_text`` prints it as ``irtrack-run --whole-wing --table`` does.
"""

from __future__ import annotations

import numpy as np

from irtrack.closedloop.wing.case import run_wing_case
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.scenario import N_STATIONS
from irtrack.closedloop.wing.table import aggregate_wing, format_wing_table

STATION_COLUMNS = [f"rms_z{i + 1}_mm" for i in range(N_STATIONS)]
METRICS = [(n, "float") for n in ("rms_mm", *STATION_COLUMNS, "du_rms_deg", "at_limit_pct",
                                  "total_variation_deg_s", "reversals_per_s", "held_pct")]
METRICS += [("diverged", "bool")]
SHAPE = [("shape", "str")]
IDEALISATIONS = (
    "Simulation, not the wing: synthetic_data/plant.py for all six modules (second-order "
    "servos, a play operator per servo, the TRIC maps, a linear skin joining neighbours, a "
    "12 Hz flap mode per station); the gust a load on the flap mode, not an aerodynamic model; "
    "the model sensor z + 0.05 mm noise 6 ms late at 250 FPS; the FF map and the play widths "
    "identified through the run's sensor before each set-up's runs.")


def wing_row(run, scenario, params, identity: dict, plant: dict) -> dict:
    """The row of one whole-wing run (module docstring), untyped."""
    ident = wing_identification(scenario, params)
    fig, _ = run_wing_case(scenario, params, ident, run.factory, options=dict(run.options))
    row = {**identity, "shape": run.shape, **plant}
    for name, _ in METRICS:
        if name not in STATION_COLUMNS:
            row[name] = getattr(fig, name)
    row.update(zip(STATION_COLUMNS, fig.rms_per_station_mm, strict=True))
    return row


def summarise(rows: list[dict]) -> dict:
    """{"runs", "cells"}: wing.table.aggregate_wing of the rows (step times not in rows)."""
    figures = [{**r, "rms_per_station_mm": [r[c] for c in STATION_COLUMNS],
                "step_ms_p50": np.nan, "step_ms_p99": np.nan} for r in rows]
    cells = aggregate_wing(figures)
    for c in cells:
        c.pop("step_ms_p50"), c.pop("step_ms_p99")
    return {"runs": len(rows), "cells": cells, "idealisations": IDEALISATIONS}


def render_text(summary: dict, campaign: str) -> str:
    """The report's Markdown: the whole-wing table over seeds."""
    return "\n".join([
        f"# irtrack-sweep report: {campaign} (whole wing, {summary['runs']} runs)", "",
        "RMS over the 12 stations on the steady window, mean [95 % interval over seeds];"
        " improvement over FF paired by seed (%); command total variation (deg/s), reversals"
        " per second, share at a servo limit, share held, runs diverged.", "", "```",
        format_wing_table(summary["cells"]), "```", "", summary["idealisations"], ""])
