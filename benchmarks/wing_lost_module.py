"""The whole wing with one module unseen for 2 s: how far the stations still seen move from
their error without the loss, and whether the hidden module is held.

    .venv/bin/python benchmarks/wing_lost_module.py [--seeds 101,102,103,104]
        [--shapes uniform,twist,wave,step] [--json FILE]

For each shape, with and without the gust (model sensor, strong-skin plant, the scenario of
irtrack-run --whole-wing; run and set-up seeds ``--seeds``: use seeds >= 100, which neither
the table nor the tests use), runs the multivariable law once as it is and then once per
module with that module's two stations unmeasured over 7-9 s (closedloop.sim.hidden_stations:
a lost camera that alone saw its LEDs; the step changes shape at 8 s), taking the module back
either over the law's default module_return_samples (30 samples, 0.5 s) or at once (0). Per
run: the worst ratio, over the stations still seen, of the station's RMS error over the
steady window to its RMS without the loss (the issue's goal: <= 1.5), and whether the hidden
servos kept their command from 0.05 s into the loss to its end. Prints per shape and gust the
worst and median ratio over seeds and modules and the share within 1.5 for both ways of
taking the module back; ``--json FILE`` writes every run's figures (an old FILE kept as
FILE.bak).
"""

from __future__ import annotations

import argparse

import numpy as np
from wing_args import add_seeds, add_shapes

from irtrack.closedloop.experiments.factories import SENSORS
from irtrack.closedloop.experiments.grid import map_runs
from irtrack.closedloop.sim.hidden_stations import HiddenStations
from irtrack.closedloop.wing.case import run_wing_case
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.scenario import N_STATIONS, SHAPES, WingScenario
from irtrack.io.files import write_json
from irtrack.records.file_safety import check_output
from synthetic_data.plant import N_MODULES, STRONG_SKIN_TOML, PlantParams

LOST_S = (7.0, 9.0)
GOAL_RATIO = 1.5
RETURNS = {"over 0.5 s": 30, "at once": 0}


def one_case(job) -> list[dict]:
    """Every module hidden in turn on one scenario: a figures dict per (module, return)."""
    scenario, = job
    params = PlantParams.from_toml(STRONG_SKIN_TOML)
    ident = wing_identification(scenario, params)
    clean, _ = run_wing_case(scenario, params, ident, "multivariable")
    rows = []
    for k in range(N_MODULES):
        hidden = [2 * k, 2 * k + 1]
        seen = [i for i in range(N_STATIONS) if i not in hidden]
        for name, samples in RETURNS.items():
            sensor = HiddenStations(SENSORS["model"](scenario, params), hidden, *LOST_S)
            lost, result = run_wing_case(scenario, params, ident, "multivariable",
                                         sensor=sensor,
                                         options={"module_return_samples": samples})
            ratio = np.array(lost.rms_per_station_mm) / np.array(clean.rms_per_station_mm)
            held = (result.t_s > LOST_S[0] + 0.05) & (result.t_s < LOST_S[1])
            rows.append({"shape": scenario.shape, "disturbed": scenario.disturbed,
                         "seed": scenario.seed, "module": k, "return": name,
                         "worst_ratio": float(ratio[seen].max()),
                         "worst_station": int(np.array(seen)[np.argmax(ratio[seen])]),
                         "held": bool(np.ptp(result.u_deg[held][:, hidden], axis=0).max() == 0),
                         "diverged": bool(lost.diverged)})
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_seeds(p, "101,102,103,104")
    add_shapes(p, ",".join(SHAPES))
    p.add_argument("--json", help="write every run's figures to this JSON file")
    args = p.parse_args(argv)
    seeds, shapes = args.seeds, args.shapes
    if args.json:
        check_output(args.json, "--json")
    base = WingScenario(sensor="model")
    jobs = [(base.with_(shape=shape, disturbed=d, seed=s, setup_seed=s),)
            for shape in shapes for d in (False, True) for s in seeds]
    rows = [r for case_rows in map_runs(one_case, jobs, desc="whole wing, a module lost")
            for r in case_rows]
    print(f"module unseen {LOST_S[0]:g}-{LOST_S[1]:g} s, seeds {','.join(map(str, seeds))}:"
          f" worst ratio of a station still seen to its RMS without the loss"
          f" (goal <= {GOAL_RATIO:g})")
    print(f"{'shape':7s} {'gust':4s} {'return':10s} {'worst':>6s} {'median':>7s}"
          f" {'<= 1.5':>7s} {'held':>5s} {'div':>4s}")
    for shape in shapes:
        for d in (False, True):
            for name in RETURNS:
                sel = [r for r in rows if r["shape"] == shape and r["disturbed"] == d
                       and r["return"] == name]
                w = np.array([r["worst_ratio"] for r in sel])
                print(f"{shape:7s} {'yes' if d else 'no':4s} {name:10s} {w.max():6.2f}"
                      f" {np.median(w):7.2f} {np.mean(w <= GOAL_RATIO):7.0%}"
                      f" {all(r['held'] for r in sel)!s:>5s}"
                      f" {sum(r['diverged'] for r in sel):4d}")
    for name in RETURNS:
        w = np.array([r["worst_ratio"] for r in rows if r["return"] == name])
        print(f"all     {'':4s} {name:10s} {w.max():6.2f} {np.median(w):7.2f}"
              f" {np.mean(w <= GOAL_RATIO):7.0%}")
    if args.json:
        write_json(args.json, {"seeds": seeds, "lost_s": LOST_S, "runs": rows}, "--json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
