"""irtrack-run --whole-wing: all twelve servos on all twelve stations (issue 25).

    irtrack-run --whole-wing --table [--sensor model] [--seeds 5] [--json R] [--plots DIR]
        every controller (ff, multivariable, decentralised, decentralised-tuned, pid) on every
        spanwise reference (uniform, twist, wave, step), with and without the gust, over seeds
    irtrack-run --whole-wing [--shape wave] [--disturbance on] [--controller multivariable]
        one reference: FF, multivariable and decentralised (or FF and the one named), --seeds
    irtrack-run --whole-wing --scenario my_wing.toml     a copy of the shipped whole_wing.toml

The plant is synthetic_data/plant_strong_skin.toml unless --plant names another (the default
plant's skin couples the modules weakly: README, "The whole wing"). The sensor is the cameras
by default (irtrack's own calibration; the identification through them); --sensor model for
speed. Options that do not apply are refused; outputs are written together at the end, all
or none.
"""

from __future__ import annotations

import time
from dataclasses import asdict, fields
from pathlib import Path

from irtrack.cli.run_options import OptionError, _check_faults, _flag
from irtrack.closedloop.wing.controllers import WING_CONTROLLER_LABELS, WING_CONTROLLERS
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.plots import plot_spanwise, plot_station_error
from irtrack.closedloop.wing.scenario import SHAPES, WingScenario
from irtrack.closedloop.wing.table import (
    CONTROLLER_ORDER,
    aggregate_wing,
    format_wing_table,
    run_wing_grid,
    step_times,
    wing_scenarios,
)
from irtrack.io.files import Outputs, json_writer
from irtrack.io.user_cache import use_cache_dir
from irtrack.records.file_safety import check_folder, check_output
from synthetic_data.plant import STRONG_SKIN_TOML, PlantParams

SINGLE_CONTROLLERS = ("ff", "multivariable", "decentralised")  # one reference (PID: --table)
HONOURED = {"whole_wing", "table", "shape", "seeds", "seed", "sensor", "json", "plots", "plant",
            "scenario", "processes", "disturbance", "controller", "fault", "calibration",
            "render", "latency_model", "cache_dir"}
VISION_ONLY = ("calibration", "render", "latency_model", "cache_dir")
IDEALISATIONS = (
    "plant: synthetic (servo 2nd order, backlash play operator, TRIC kinematics, skin "
    "coupling, 12 Hz flap mode); the gust is a load on the flap mode as a static displacement,"
    " not an aerodynamic model",
    "model sensor: z + 0.05 mm Gaussian noise, 6 +- 0.5 ms latency, every 250 FPS frame",
    "vision sensor: rendered LED tiles, irtrack's own wand calibration, latency drawn from "
    "5-7 ms (the paper's), the newest frame at each 60 Hz link tick",
    "RMS: measurement minus reference on the camera frames the host measured, steady window",
)


def add_arguments(parser) -> None:
    parser.add_argument("--whole-wing", action="store_true",
                        help="the whole wing: twelve servos on twelve stations, spanwise shape "
                        "references (with --table: every controller on every reference)")
    parser.add_argument("--shape", choices=SHAPES,
                        help="--whole-wing: the spanwise reference (default wave): uniform "
                        "camber sweep, linear twist, travelling wave, step between two "
                        "load-alleviation shapes")


def _check(args, given: set[str]) -> None:
    for dest in sorted(given - HONOURED):
        raise OptionError(f"{_flag(dest)} does not apply to --whole-wing; drop it")
    if args.sensor not in ("model", "vision"):
        raise OptionError(f"--whole-wing runs with --sensor model or vision, not {args.sensor}")
    for dest in VISION_ONLY:
        if dest in given and args.sensor != "vision":
            raise OptionError(f"{_flag(dest)} applies to --sensor vision (the cameras); drop it")
    if args.table and given & {"shape", "controller", "disturbance", "fault"}:
        dest = sorted(given & {"shape", "controller", "disturbance", "fault"})[0]
        raise OptionError(f"{_flag(dest)} does not apply to --whole-wing --table: the table runs"
                          " every controller on every reference with and without the gust;"
                          " drop it")
    if "controller" in given and args.controller not in WING_CONTROLLERS:
        raise OptionError(f"--controller {args.controller!r}: the whole wing's controllers are"
                          f" {', '.join(WING_CONTROLLERS)}")
    if args.disturbance == "middle" and "disturbance" in given:
        raise OptionError("--disturbance middle is the single module's; --whole-wing takes on"
                          " (the gust) or off")
    if args.fault:
        _check_faults(args, "single")
    if args.seeds is not None and not 1 <= args.seeds <= 1000:
        raise OptionError(f"--seeds {args.seeds}: expected 1 to 1000")
    if args.processes is not None and not 1 <= args.processes <= 256:
        raise OptionError(f"--processes {args.processes}: expected 1 to 256")
    if args.plots:
        check_folder(args.plots, "--plots")


def _base(args, given: set[str]) -> WingScenario:
    """The scenario: --scenario TOML (default the shipped one's values, sensor from the
    options) with the options given beside it."""
    chosen = {"sensor": args.sensor, "seed": args.seed}
    if "shape" in given:
        chosen["shape"] = args.shape
    if "disturbance" in given:
        chosen["disturbed"] = args.disturbance == "on"
    if args.calibration is not None:
        chosen["calibration"] = str(args.calibration)
    for dest in ("render", "latency_model"):
        if dest in given:
            chosen[dest] = getattr(args, dest)
    if args.fault:
        chosen["faults"] = tuple(args.fault)
    if args.scenario:
        if "sensor" not in given:
            chosen.pop("sensor")
        if "seed" not in given:
            chosen.pop("seed")
        return WingScenario.from_toml(args.scenario, **chosen)
    defaults = {f.name: getattr(WingScenario(), f.name) for f in fields(WingScenario)}
    return WingScenario(**{**defaults, **chosen})


def run(args, given: set[str]) -> int:
    """irtrack-run --whole-wing (module docstring); returns the exit status."""
    _check(args, given)
    if args.cache_dir:
        use_cache_dir(check_folder(args.cache_dir, "--cache-dir"))
    plant_path = Path(args.plant) if args.plant else STRONG_SKIN_TOML
    params = PlantParams.from_toml(plant_path)
    base = _base(args, given)
    inputs = [p for p in (args.plant, args.scenario, args.calibration) if p]
    if args.json:
        check_output(args.json, "--json", inputs)
    n = args.seeds or (5 if args.table else 1)
    seeds = range(base.seed, base.seed + n)
    if args.table:
        scenarios = wing_scenarios(SHAPES, base, seeds)
        controllers = CONTROLLER_ORDER
    else:
        scenarios = wing_scenarios((base.shape,), base, seeds, disturbed=(base.disturbed,))
        controllers = SINGLE_CONTROLLERS if "controller" not in given else tuple(
            dict.fromkeys(("ff", args.controller)))
    t0 = time.perf_counter()
    rows = run_wing_grid(scenarios, controllers, params, processes=args.processes,
                         with_trace=args.plots is not None)
    wall = time.perf_counter() - t0
    cells = aggregate_wing(rows)
    idents = {s.setup: wing_identification(s, params) for s in scenarios}
    doc = {
        "mode": "whole-wing", "sensor": base.sensor, "plant": str(plant_path),
        "plant_params": asdict(params), "seeds": list(seeds), "n_runs": len(rows),
        "controllers": {c: WING_CONTROLLER_LABELS[c] for c in controllers},
        "scenario": asdict(base), "grid": cells, "step_time_ms": step_times(rows),
        "identification": {str(k): v.as_dict() for k, v in idents.items()},
        "runs": [{k: v for k, v in r.items() if k != "_trace"} for r in rows],
        "idealisations": list(IDEALISATIONS), "wall_s": wall,
    }
    paths = []
    with Outputs(inputs) as out:  # all or nothing
        if args.json:
            out.write(args.json, json_writer(doc), "--json")
        if args.plots:
            paths = (plot_spanwise(rows, args.plots, controllers, outputs=out)
                     + plot_station_error(cells, args.plots, controllers, outputs=out))
    print(f"whole wing: {len(rows)} runs ({len(controllers)} controllers x {len(scenarios)}"
          f" scenarios), sensor {base.sensor}, plant {plant_path}, seeds {seeds.start}.."
          f"{seeds.stop - 1}, {wall:.0f} s")
    print(format_wing_table(cells))
    steps = ", ".join(f"{c} {v['p50_ms']:.3f} / {v['p99_ms']:.3f}"
                      for c, v in doc["step_time_ms"].items())
    print(f"controller step time on this host, P50 / P99 ms (median over runs): {steps}")
    if paths:
        print("plots:", ", ".join(str(p) for p in paths))
    return 0
