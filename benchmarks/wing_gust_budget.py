"""The whole wing's gust error budget: how much of the multivariable law's error under the gust
is the gust's low-frequency part (rejected) and how much its 0.5 s pulse and the play.

    .venv/bin/python benchmarks/wing_gust_budget.py [--seed 100] [--shapes step,twist]
        [--du-penalty P] [--backlash-source play|plan] [--backlash-scale S]
        [--backlash-threshold DEG] [--backlash-lead N] [--horizon H] [--no-play] [--json FILE]

For each shape, with and without the gust (model sensor, strong-skin plant, the scenario of
irtrack-run --whole-wing, seed and set-up seed ``--seed``: use a seed >= 100, which neither
the table nor the tests use), runs FF and the multivariable law (wing.controllers, with the
settings given over MULTIVARIABLE_HORIZON / MULTIVARIABLE_BACKLASH) and splits the law's
measured error over the steady window into bands (second-order Butterworth, zero phase: below
1 Hz, 1-5 Hz, above 5 Hz; RMS over the stations' samples, mm), inside the gusts (tip load
> 0.05 mm) and outside; beside it the gust load's own RMS in the same bands. Prints one line
per run and what the 80 % goal over FF allows the gust to add; ``--json FILE`` writes the
figures (an old FILE kept as FILE.bak). ``--no-play``: the same plant without its play
(backlash width 0) and the law without a backlash inverse, to tell what the servos behind the
60 Hz link can reject of the gust from what the play costs.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np
from scipy.signal import butter, filtfilt
from wing_args import add_shapes

from irtrack.closedloop.wing import case
from irtrack.closedloop.wing.controllers import make_multivariable
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.scenario import WingGust, WingScenario
from irtrack.io.files import write_json
from irtrack.records.file_safety import check_output
from synthetic_data.plant import STRONG_SKIN_TOML, PlantParams

BANDS_HZ = (1.0, 5.0)
GOAL_PCT = 80.0


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else math.nan


def bands(x: np.ndarray, fs_hz: float) -> dict[str, float]:
    """RMS (mm) of x (F, 12) below 1 Hz, in 1-5 Hz and above 5 Hz (zero-phase Butterworth)."""
    b1, a1 = butter(2, BANDS_HZ[0] / (fs_hz / 2))
    b5, a5 = butter(2, BANDS_HZ[1] / (fs_hz / 2))
    low = filtfilt(b1, a1, x, axis=0)
    mid = filtfilt(b5, a5, x, axis=0) - low
    return {"total": _rms(x), "below_1hz": _rms(low), "1_5hz": _rms(mid),
            "above_5hz": _rms(x - low - mid)}


def budget(scenario: WingScenario, params: PlantParams, law) -> dict:
    """FF's RMS and the law's error bands, in and outside the gusts, of one scenario."""
    ident = wing_identification(scenario, params)
    ff, _ = case.run_wing_case(scenario, params, ident, "ff")
    case.WING_CONTROLLERS["budget"] = law
    try:
        fig, result = case.run_wing_case(scenario, params, ident, "budget")
    finally:
        del case.WING_CONTROLLERS["budget"]
    t, err = case.steady_error(scenario, result)
    err = np.nan_to_num(err)
    gust = WingGust(scenario, 0)
    inside = np.array([gust.load_mm(x)[-1] > 0.05 for x in t]) if scenario.disturbed else (
        np.zeros(len(t), bool))
    return {"ff_rms_mm": ff.rms_mm, "rms_mm": fig.rms_mm,
            "improvement_pct": 100.0 * (1.0 - fig.rms_mm / ff.rms_mm),
            "bands_mm": bands(err, 1.0 / float(np.median(np.diff(t)))),
            "inside_gusts_mm": _rms(err[inside]), "outside_gusts_mm": _rms(err[~inside]),
            "inside_share": float(inside.mean()), "reversals_per_s": fig.reversals_per_s}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=100, help="run and set-up seed (>= 100: tuning)")
    add_shapes(p, "step,twist")
    p.add_argument("--du-penalty", type=float, help="the law's increment penalty")
    p.add_argument("--backlash-source", choices=("play", "plan"),
                   help="the backlash inverse: on the play state (the table's) or on the plan")
    p.add_argument("--backlash-scale", type=float, help="the backlash inverse's fraction")
    p.add_argument("--backlash-threshold", type=float,
                   help="the reversal (play) or planned motion (plan) that flips it, deg")
    p.add_argument("--backlash-lead", type=int,
                   help="plan source: planned increments read ahead, samples")
    p.add_argument("--horizon", type=int, help="the law's horizon, samples")
    p.add_argument("--no-play", action="store_true",
                   help="the plant without its play, the law without a backlash inverse")
    p.add_argument("--json", help="write the figures to this JSON file")
    args = p.parse_args(argv)
    shapes = args.shapes
    if args.json:
        check_output(args.json, "--json")
    if args.backlash_lead is not None and args.backlash_source != "plan":
        p.error("--backlash-lead applies to --backlash-source plan only")
    given = (("backlash_source", args.backlash_source), ("backlash_scale", args.backlash_scale),
             ("backlash_threshold_deg", args.backlash_threshold),
             ("backlash_lead_steps", args.backlash_lead))
    if args.no_play and any(v is not None for _, v in given):
        p.error("--no-play has no backlash inverse: drop the --backlash-* options")
    params = PlantParams.from_toml(STRONG_SKIN_TOML)
    if args.no_play:
        params = replace(params, backlash_width_deg=0.0)
    over = {k: v for k, v in (("du_penalty", args.du_penalty), ("horizon", args.horizon))
            if v is not None}
    backlash = ({"backlash_inverse": False} if args.no_play
                else {k: v for k, v in given if v is not None})

    def law(pp, ident, seed):
        return make_multivariable(pp, ident, seed, backlash=backlash, **over)

    sc = WingScenario(disturbed=True, seed=args.seed, setup_seed=args.seed)
    t = np.arange(sc.settle_s, sc.duration_s, 1.0 / 250.0)
    load = np.array([WingGust(sc, 0).load_mm(x) for x in t])
    out = {"seed": args.seed, "settings": {**over, **backlash}, "gust_load_bands_mm":
           bands(load, 250.0), "runs": {}}
    print("gust load at the stations, steady window: " + ", ".join(
        f"{k} {v:.3f}" for k, v in out["gust_load_bands_mm"].items()) + " mm")
    for shape in shapes:
        for disturbed in (False, True):
            r = budget(sc.with_(shape=shape, disturbed=disturbed), params, law)
            out["runs"][f"{shape}/{'gust' if disturbed else 'calm'}"] = r
            print(f"{shape:7s} {'gust' if disturbed else 'calm'}: FF {r['ff_rms_mm']:.3f} mm,"
                  f" multivariable {r['rms_mm']:.3f} mm ({r['improvement_pct']:.1f} %); bands "
                  + ", ".join(f"{k} {v:.3f}" for k, v in r["bands_mm"].items())
                  + f"; inside gusts {r['inside_gusts_mm']:.3f}, outside"
                  f" {r['outside_gusts_mm']:.3f}; {r['reversals_per_s']:.1f} reversals/s")
        calm, gust = out["runs"][f"{shape}/calm"], out["runs"][f"{shape}/gust"]
        allowed = (1.0 - GOAL_PCT / 100.0) * gust["ff_rms_mm"]
        added = math.sqrt(max(gust["rms_mm"] ** 2 - calm["rms_mm"] ** 2, 0.0))
        room = math.sqrt(max(allowed**2 - calm["rms_mm"] ** 2, 0.0))
        print(f"{shape:7s} the gust adds {added:.3f} mm to the law's error; {GOAL_PCT:.0f} % over"
              f" FF allows {room:.3f} mm (RMS <= {allowed:.3f} mm)")
    if args.json:
        write_json(args.json, out, "--json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
