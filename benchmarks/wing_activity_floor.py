"""The whole wing's command activity floor: what an ideal command would move on each reference.

    .venv/bin/python benchmarks/wing_activity_floor.py [--seeds 100,101,102] [--json FILE]

For each shape, with the gust (model sensor, strong-skin plant, the scenario of irtrack-run
--whole-wing; seeds ``--seeds``: use seeds >= 100, which neither the table nor the tests use),
the linkage path that cancels the error exactly through the identified static map
(z = K u + c, wing.identify, measured through the sensor): u = K^-1 (r - c) for the reference
r alone (FF's command) and u = K^-1 (r - c - load) with the gust's load as well; each also
through a perfect inverse of the plant's true play (the servo at the linkage plus half the
play on the side of the linkage's motion). No servo lag, no noise, no feedback: a floor for
any law that tracks through the play (and rejects the gust), not a command a servo could
follow. Prints the command's total variation (deg/s, mean over the servos, the steady
window), mean over seeds, and each as a multiple of FF's; ``--json FILE`` writes them (an old
FILE kept as FILE.bak).
"""

from __future__ import annotations

import argparse

import numpy as np

from controller.metrics import command_rates
from irtrack.closedloop.wing.case import GUST_SEED_OFFSET
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.scenario import SHAPES, WingGust, WingScenario
from irtrack.io.files import write_json
from irtrack.records.file_safety import check_output
from synthetic_data.plant import STRONG_SKIN_TOML, PlantParams

DT_S = 1.0 / 60.0  # the link's sample
PATHS = ("ff", "ff through the play", "gust cancelled", "gust cancelled through the play")


def through_play(u_link: np.ndarray, width_deg: np.ndarray) -> np.ndarray:
    """The servo command (T, m) deg that puts the linkage on u_link (T, m) through a play of
    width_deg (m,): the linkage plus half the play on the side it moves to (kept while it
    stands still)."""
    du = np.diff(u_link, axis=0)
    side = np.zeros_like(u_link)
    cur = np.sign(du[0])
    for i in range(len(u_link)):
        if i:
            cur = np.where(du[i - 1] != 0.0, np.sign(du[i - 1]), cur)
        side[i] = cur
    return u_link + 0.5 * side * width_deg


def floors(scenario: WingScenario, params: PlantParams) -> dict:
    """Total variation (deg/s) of the four ideal paths (PATHS) of one scenario."""
    ident = wing_identification(scenario, params)
    k_inv = np.linalg.inv(ident.static_gain_mm_per_deg)
    t = np.arange(0.0, scenario.total_s, DT_S)
    t = t[t >= scenario.settle_s]
    ref = np.array([scenario.reference(x) for x in t]).reshape(len(t), -1)
    gust = WingGust(scenario, scenario.seed + GUST_SEED_OFFSET)
    load = np.array([gust.load_mm(x) for x in t])
    u_ff = (ref - ident.offset_mm) @ k_inv.T
    u_gust = (ref - ident.offset_mm - load) @ k_inv.T
    width = params.backlash_per_servo_deg()
    paths = (u_ff, through_play(u_ff, width), u_gust, through_play(u_gust, width))
    return {name: float(np.mean(command_rates(u, DT_S)[0]))
            for name, u in zip(PATHS, paths, strict=True)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="100,101,102",
                   help="comma-separated run and set-up seeds (>= 100: not the table's)")
    p.add_argument("--json", help="write the figures to this JSON file")
    args = p.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        p.error(f"--seeds: expected comma-separated integers, found {args.seeds!r}")
    if args.json:
        check_output(args.json, "--json")
    params = PlantParams.from_toml(STRONG_SKIN_TOML)
    base = WingScenario(sensor="model", disturbed=True)
    out = {"seeds": seeds, "shapes": {}}
    print(f"{'shape':8s}" + "".join(f" {name:>32s}" for name in PATHS) + "  [deg/s (x FF)]")
    for shape in SHAPES:
        runs = [floors(base.with_(shape=shape, seed=s, setup_seed=s), params) for s in seeds]
        mean = {k: float(np.mean([r[k] for r in runs])) for k in PATHS}
        out["shapes"][shape] = mean
        print(f"{shape:8s}" + "".join(
            f" {mean[k]:24.1f} ({mean[k] / mean['ff']:4.1f} x)" for k in PATHS), flush=True)
    if args.json:
        write_json(args.json, out, "--json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
