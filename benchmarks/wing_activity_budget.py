"""The whole wing's command activity budget: how much of the multivariable law's total variation
is its own tracking, how much the sensor's noise and the exploration fed through, and how much
crossing the play.

    .venv/bin/python benchmarks/wing_activity_budget.py [--seeds 100,101,102]
        [--shapes step,twist] [--json FILE]

For each shape, with and without the gust (model sensor, strong-skin plant, the scenario of
irtrack-run --whole-wing; run and set-up seeds ``--seeds``: use seeds >= 100, which neither
the table nor the tests use), runs FF and the multivariable law (wing.controllers, the
table's settings) in five set-ups that remove one source of activity after another:

- as run: the table's plant, sensor and law;
- no noise: the measurement model without its 0.05 mm noise;
- no noise, no exploration: and the law without its closed-loop exploration (0.05 deg);
- no play: the plant without its play, the law without a backlash inverse (noise as run);
- no play, noise, exploration: all three removed.

Prints per set-up the mean over seeds of the law's RMS (mm), its improvement over FF in the
same set-up (%), and the command's total variation (deg/s) and reversals (> 0.5 deg) per
second, mean over the servos, beside FF's total variation; ``--json FILE`` writes them (an old
FILE kept as FILE.bak).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
from wing_args import add_seeds, add_shapes

from irtrack.closedloop.sim.loop import ModelSensor
from irtrack.closedloop.wing import case
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.scenario import WingScenario
from irtrack.io.files import write_json
from irtrack.records.file_safety import check_output
from synthetic_data.plant import STRONG_SKIN_TOML, PlantParams

NO_EXPLORATION = {"exploration_std_closed_deg": 0.0}
NO_INVERSE = {"backlash": {"backlash_inverse": False}}
# name: (plant without play, sensor noise mm, the law's options)
SETUPS = {
    "as run": (False, 0.05, {}),
    "no noise": (False, 0.0, {}),
    "no noise, no exploration": (False, 0.0, NO_EXPLORATION),
    "no play": (True, 0.05, NO_INVERSE),
    "no play, noise, exploration": (True, 0.0, {**NO_EXPLORATION, **NO_INVERSE}),
}
FIGURES = ("rms_mm", "improvement_pct", "total_variation_deg_s", "reversals_per_s",
           "ff_total_variation_deg_s")


def one_run(scenario: WingScenario, no_play: bool, noise_mm: float, options: dict) -> dict:
    """FF and the multivariable law on one scenario in one set-up: their figures."""
    params = PlantParams.from_toml(STRONG_SKIN_TOML)
    if no_play:
        params = replace(params, backlash_width_deg=0.0)
    ident = wing_identification(scenario, params)

    def sensor():
        return ModelSensor(noise_mm=noise_mm, seed=scenario.seed + 7919)

    ff, _ = case.run_wing_case(scenario, params, ident, "ff", sensor=sensor())
    law, _ = case.run_wing_case(scenario, params, ident, "multivariable", sensor=sensor(),
                                options=options)
    return {"rms_mm": law.rms_mm, "improvement_pct": 100.0 * (1.0 - law.rms_mm / ff.rms_mm),
            "total_variation_deg_s": law.total_variation_deg_s,
            "reversals_per_s": law.reversals_per_s,
            "ff_total_variation_deg_s": ff.total_variation_deg_s}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_seeds(p, "100,101,102")
    add_shapes(p, "step,twist")
    p.add_argument("--json", help="write the figures to this JSON file")
    args = p.parse_args(argv)
    seeds, shapes = args.seeds, args.shapes
    if args.json:
        check_output(args.json, "--json")
    base = WingScenario(sensor="model")
    out = {"seeds": seeds, "cells": {}}
    print(f"{'shape':7s} {'gust':4s} {'set-up':28s} {'RMS mm':>7s} {'vs FF %':>8s}"
          f" {'TV deg/s':>9s} {'rev/s':>6s} {'FF TV':>6s}")
    for shape in shapes:
        for disturbed in (False, True):
            cell = {}
            for name, (no_play, noise, options) in SETUPS.items():
                runs = [one_run(base.with_(shape=shape, disturbed=disturbed, seed=s,
                                           setup_seed=s), no_play, noise, options)
                        for s in seeds]
                mean = {k: float(np.mean([r[k] for r in runs])) for k in FIGURES}
                cell[name] = mean
                print(f"{shape:7s} {'yes' if disturbed else 'no':4s} {name:28s}"
                      f" {mean['rms_mm']:7.3f} {mean['improvement_pct']:8.1f}"
                      f" {mean['total_variation_deg_s']:9.1f} {mean['reversals_per_s']:6.2f}"
                      f" {mean['ff_total_variation_deg_s']:6.1f}", flush=True)
            out["cells"][f"{shape}/{'gust' if disturbed else 'calm'}"] = cell
    if args.json:
        write_json(args.json, out, "--json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
