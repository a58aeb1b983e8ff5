"""irtrack-run: the morphing wing in closed loop through the cameras (Sun et al. 2022).

    irtrack-run                                   the SPEC scenario: IM-NDI, omega 3 rad/s,
                                                  A 4 mm, disturbance in the middle third,
                                                  vision in the loop, recorded in
                                                  ~/.cache/irtrack/runs/<time>.rrd
    irtrack-run --controller ff --omega 9 --disturbance on --json out.json
    irtrack-run --table [--sensor vision|model] [--seeds 10] [--json out.json] [--plots DIR]
    irtrack-run --identification                  the open-loop identification run
    irtrack-run --fault camera-bumped:cam2@8 [--fault link-burst@9 ...]   faults in one run
    irtrack-run --faults all --json f.json        the fault campaign (nominal + each fault)
    irtrack-run --whole-wing --table [--sensor model] [--seeds 5]   all twelve servos (run_wing)

Every option takes effect or is refused (run_options.check_options); bad input prints one
line and exits 2. The outputs of a run (--json, --plots, --rrd) are written together at its
end, all or none (files.Outputs; an existing file kept as .bak); Ctrl-C or SIGTERM prints
one line, leaves no temporary file and exits 130 / 143.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

from irtrack.cli.plumbing import OneLineParser, fail, loading, run_command
from irtrack.io.files import Outputs, json_writer, write_json
from irtrack.records.errors import ConfigError, IrtrackError
from irtrack.records.file_safety import check_folder, check_output, load_toml

with loading("irtrack-run"):  # seconds of imports: Ctrl-C meanwhile is one line too
    from controller.errors import ControllerError
    from irtrack.cli import run_cameras, run_natnet, run_report, run_wing
    from irtrack.cli.run_options import OptionError, check_options, parse_dark_camera
    from irtrack.closedloop.experiments.cases import identification_for, run_case, setup_scenario
    from irtrack.closedloop.experiments.factories import CONTROLLERS, SENSORS
    from irtrack.closedloop.experiments.grid import GRID_CONTROLLERS, grid_scenarios, run_grid
    from irtrack.closedloop.experiments.identification import run_identification
    from irtrack.closedloop.experiments.literal import analyse_literal
    from irtrack.closedloop.experiments.runner import HOST_PRIORITIES, run_vision_case
    from irtrack.closedloop.experiments.scenario import OMEGAS_RAD_S, Scenario
    from irtrack.closedloop.realtime import camera_sensor, natnet_sensor  # noqa: F401 - sensors
    from irtrack.closedloop.results.over_seeds import aggregate
    from irtrack.closedloop.results.plots import plot_error_distributions, plot_loops
    from irtrack.io.recording import held_recordings, move_from
    from irtrack.io.user_cache import recordings_dir, use_cache_dir
    from synthetic_data.plant import PlantParams

PROG = "irtrack-run"
AUTO_RRD = Path("<cache>/runs/<time>.rrd")  # stands for user_cache.recordings_dir() /
# <YYYYmmdd-HHMMSS>.rrd
TABLE_SEEDS = 10
DEFAULTS = {"controller": "imndi", "omega": 3.0, "amplitude_mm": 4.0, "disturbance": "middle",
            "seed": 0, "sensor": "vision", "render": "object", "frames": "auto",
            "latency_model": "paper"}


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog=PROG,
        description="Closed-loop tracking of the morphing wing: FF, IM-NDI and baselines "
        "(Sun et al. 2022, Tables I-II) in simulation. Options that do not apply to the "
        "chosen mode or sensor are refused.",
    )
    p.add_argument("--table", action="store_true",
                   help="run the paper's grid (FF and the controllers x omega x disturbed x"
                   " seeds); honours --omega, --controller (FF beside it), --seeds")
    p.add_argument("--json", type=Path, metavar="PATH", help="write the figures as JSON")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write PNG figures into DIR")
    p.add_argument("--controller", help="ff, imndi (recommended, default), imndi-paper"
                   " (literal eq. 23), indi, pid")
    p.add_argument("--omega", type=float, help="reference angular frequency, rad/s (default 3;"
                   " --table: the grid at this omega only)")
    p.add_argument("--amplitude-mm", type=float, help="reference amplitude, mm (default 4)")
    p.add_argument("--disturbance", nargs="?", const="on", choices=("middle", "on", "off"),
                   help="modules 1 and 3 driven open loop (the paper's disturbance): 'middle' "
                   "= during the middle third of the run (default), 'on' (or the bare flag) = "
                   "from 4 s to the end as in the paper's Table II, 'off'")
    p.add_argument("--duration-s", type=float,
                   help="run length, s (default: settle 6 s + max(4 cycles, 4 s))")
    p.add_argument("--seed", type=int, help="seed of the run: noise, exploration, calibration,"
                   " identification (default 0; with --seeds N the first of N)")
    p.add_argument("--seeds", type=int, metavar="N",
                   help=f"run N seeds and report means with 95 %% intervals (default"
                   f" {TABLE_SEEDS} with --table, else 1)")
    p.add_argument("--sensor", help="vision (render, detect, reconstruct: default), model "
                   "(measurement model: z + 0.05 mm noise, 6 ms delay), natnet (a NatNet "
                   "stream, in real time: see --natnet-server, --servo-link) or cameras (live "
                   "cameras, in real time: see --rig)")
    p.add_argument("--render", choices=("object", "grayscale"),
                   help="vision: object-mode tiles (fast, default) or whole grey frames")
    p.add_argument("--frames", choices=("auto", "every", "newest"),
                   help="frames the host measures: every 250 FPS frame, or the newest one "
                   "ready at each 60 Hz link tick (latest-frame-wins); auto (default) = newest "
                   "for vision, every for the model")
    p.add_argument("--calibration", type=Path, metavar="CAL.toml|true",
                   help="vision: the rig the tracker uses. Default: irtrack's own calibration "
                   "from rendered wand frames (made on the first run, up to a minute, kept "
                   "under <cache>/calibration/ and reused); CAL.toml: a file from "
                   "irtrack-calibrate; 'true': the renderer's true rig (an idealisation)")
    p.add_argument("--latency-model", nargs="?", const="paper", metavar="MODEL",
                   help="vision: the host processing time each frame set takes in simulated "
                   "time: 'paper' (default; drawn uniformly from 5-7 ms, the paper's), "
                   "'fixed:MS', or 'measured' (the host's own time: depends on the machine "
                   "and its load, so runs do not repeat)")
    p.add_argument("--dark-camera", metavar="NAME@T",
                   help="vision: camera NAME delivers black frames from T seconds on")
    p.add_argument("--fault", action="append", metavar="SPEC",
                   help="a fault of the run, NAME[:PARAM]@START[+DURATION] (s), repeatable; "
                   "camera faults (vision only): camera-dark[:CAM], cameras-dark[:KEPT], "
                   "occlusion[:SHARE], led-dead[:LED], ghosts[:N], camera-bumped[:CAM], "
                   "frame-drop[:CAM]; host: processing-spike[:MS]; link: link-loss[:SHARE], "
                   "link-burst; controller input: measurement-nan (vision or model sensor; "
                   "see irtrack.closedloop.sim.faults)")
    p.add_argument("--faults", metavar="all|NAMES",
                   help="run the fault campaign: the nominal case and each fault (all, or "
                   "comma-separated names such as camera-bumped,led-dead), vision in the loop,"
                   " the default scenario; prints a table, --json writes 'faults'")
    p.add_argument("--rrd", nargs="?", const=AUTO_RRD, type=Path, metavar="PATH",
                   help="vision: write a Rerun recording (the bare flag: <cache>/runs/<time>.rrd);"
                   " the run without any argument records there by default, scripted runs only "
                   "when asked, so that sweeps do not fill the disk")
    p.add_argument("--spawn", action="store_true",
                   help="vision: stream to a Rerun viewer on this machine")
    p.add_argument("--serve-web", action="store_true",
                   help="vision: serve a Rerun web viewer on 127.0.0.1:9090 until Ctrl-C")
    p.add_argument("--host-priority", choices=HOST_PRIORITIES,
                   help="vision, one run: the scheduling of the host's timed span images -> z;"
                   " 'realtime' (default) = SCHED_FIFO 1 where the system allows it, so that"
                   " other processes do not land in it; 'normal' = the process's own. The"
                   " simulation is the same either way; the JSON's latency_priority says which"
                   " held")
    p.add_argument("--compare-ff", action="store_true",
                   help="also run FF on the same case and print the improvement (default "
                   "with --sensor model)")
    p.add_argument("--plant", type=Path, metavar="TOML",
                   help="plant parameters (plant.toml layout)")
    p.add_argument("--scenario", type=Path, metavar="TOML",
                   help="scenario TOML (keys: the fields of "
                   "irtrack.closedloop.experiments.scenario.Scenario); options given beside it "
                   "override its values; with --table, the settings of every cell")
    p.add_argument("--processes", type=int, help="worker processes for --table and --seeds")
    p.add_argument("--identification", action="store_true",
                   help="run the open-loop identification experiment through --sensor and "
                   "print its error")
    p.add_argument("--why-literal", action="store_true",
                   help="measure why the literal eq. (23) falls short (G11, limit cycle, ...)"
                   " through --sensor, with the stability of its two kd readings and the law at"
                   " 60 and 500 Hz side by side")
    p.add_argument("--host-rate-hz", type=float, metavar="HZ",
                   help="imndi-paper, model sensor: identifier and law at HZ on the host (the "
                   "paper: 500) on the samples held between 60 Hz link ticks")
    p.add_argument("--rls-on", choices=("every", "fresh"),
                   help="with --host-rate-hz: RLS on every host step (default) or on fresh "
                   "samples only")
    p.add_argument("--kd-form", choices=("explicit", "implicit"),
                   help="imndi-paper, model sensor: eq. (21) as printed (explicit, default; "
                   "unstable for kd > 1 with an exact model) or de taken at t+1 (implicit)")
    p.add_argument("--cache-dir", type=Path, metavar="DIR",
                   help="<cache>: where irtrack's own calibrations and the bare --rrd's"
                   " recordings are kept (default: $IRTRACK_CACHE, else the user's cache"
                   " folder, ~/.cache/irtrack)")
    run_natnet.add_arguments(p)
    run_cameras.add_arguments(p)
    run_wing.add_arguments(p)
    return p


def _given(args, parser) -> set[str]:
    """The options the user typed: those whose value differs from argparse's default."""
    return {a.dest for a in parser._actions
            if a.dest != "help" and getattr(args, a.dest, None) != a.default}


_fail = partial(fail, PROG, label="")


def main(argv: list[str] | None = None) -> int:
    # Ctrl-C or SIGTERM: the outputs are written last, whole
    return run_command(PROG, lambda: _main(argv), "; no output was written")


def _main(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or the one-line usage error of OneLineParser
        return int(exc.code or 0)
    try:
        given = _given(args, parser)
        for dest, value in DEFAULTS.items():
            if getattr(args, dest) is None:
                setattr(args, dest, value)
        if not argv:  # the built-in scenario: record it
            args.rrd = AUTO_RRD
        if args.whole_wing:
            return run_wing.run(args, given)
        if args.controller not in CONTROLLERS:
            raise OptionError(f"--controller {args.controller!r}: expected one of"
                              f" {', '.join(sorted(CONTROLLERS))}")
        if args.sensor not in SENSORS:
            raise OptionError(f"--sensor {args.sensor!r}: expected one of"
                              f" {', '.join(sorted(SENSORS))}")
        mode = check_options(args, given)
        if args.cache_dir:
            use_cache_dir(check_folder(args.cache_dir, "--cache-dir"))
        if args.json:
            check_output(args.json, "--json", _inputs(args))
        params = PlantParams.from_toml(args.plant) if args.plant else PlantParams.from_toml()
        if mode == "identification":
            return _identification(params, args)
        if mode == "why_literal":
            return _why_literal(params, args)
        if mode == "faults":
            return _faults(params, args, given)
        if mode == "table":
            return _table(params, args, given)
        return _single(params, args, given)
    except (IrtrackError, ControllerError) as exc:
        return _fail(str(exc))
    except OSError as exc:  # a file that cannot be read (outputs raise OutputError)
        return _fail(f"cannot use {exc.filename or 'a file'}: {exc.strerror or exc}; check the"
                     " path and its permissions")


def _inputs(args) -> list[Path]:
    """The files the run reads, the calibration a scenario TOML names included: no output
    may be one of them."""
    paths = [p for p in (args.plant, args.scenario, args.calibration) if p]
    if args.scenario and not args.calibration:
        named = load_toml(args.scenario, "scenario file", ConfigError).get("calibration")
        if isinstance(named, str) and named not in ("", "true"):
            paths.append(Path(named))
    return paths


def _scenario(args, given: set[str]) -> Scenario:
    """The Scenario of a run: --scenario TOML (if any) with the options given beside it, else
    the options (and their defaults)."""
    fields = {"controller": args.controller, "omega_rad_s": args.omega,
              "amplitude_mm": args.amplitude_mm, "duration_s": args.duration_s,
              "sensor": args.sensor, "seed": args.seed, "render": args.render,
              "frames": args.frames, "calibration": str(args.calibration or ""),
              "latency_model": args.latency_model, "faults": tuple(args.fault or ())}
    dest_of = {"omega_rad_s": "omega", "amplitude_mm": "amplitude_mm", "faults": "fault"}
    if args.dark_camera:
        name, at = parse_dark_camera(args.dark_camera)
        fields.update(dark_camera=name, dark_at_s=at)
        dest_of.update(dark_camera="dark_camera", dark_at_s="dark_camera")
    if args.scenario:
        chosen = {k: v for k, v in fields.items() if dest_of.get(k, k) in given}
        scenario = Scenario.from_toml(args.scenario, **chosen)
    else:
        scenario = Scenario(**fields)
    return scenario


def _with_disturbance(scenario: Scenario, args, given: set[str]) -> Scenario:
    """--disturbance on / off / middle (the default, unless a scenario TOML says otherwise)."""
    if args.disturbance == "on":
        return replace(scenario, disturbed=True)
    if args.disturbance == "off":
        return replace(scenario, disturbed=False)
    if args.scenario and "disturbance" not in given:
        return scenario
    third = scenario.total_s / 3
    return replace(scenario, disturbed=True, disturbance_on_s=third, disturbance_off_s=2 * third)


def _single(params, args, given: set[str]) -> int:
    base = _with_disturbance(_scenario(args, given), args, given)
    if base.sensor == "natnet":
        return run_natnet.run(args, params, base)
    if base.sensor == "cameras":
        return run_natnet.run(args, params, base, run_cameras.loop)
    inputs = _inputs(args)
    n = args.seeds or 1
    rrd = args.rrd
    if rrd == AUTO_RRD:
        rrd = recordings_dir() / f"{time.strftime('%Y%m%d-%H%M%S')}.rrd"
    if rrd:
        check_output(rrd, "--rrd", inputs)
    compare = base.controller != "ff" and (args.compare_ff or base.sensor == "model")
    runs, recorder = [], None
    with held_recordings() as recordings:  # the recording is committed with the other outputs
        for k in range(n):
            scenario = replace(base, seed=base.seed + k)
            t0 = time.perf_counter()
            vision = None
            if scenario.sensor == "vision":
                fig, vision, result, recorder = run_vision_case(
                    scenario, params, rrd=rrd, spawn=args.spawn, serve_web=args.serve_web,
                    realtime=args.host_priority != "normal")
            else:
                fig, result = run_case(scenario, params,
                                       controller_overrides=_literal_options(args))
            wall = time.perf_counter() - t0
            ff = run_case(replace(scenario, controller="ff"), params)[0] if compare else None
            runs.append(run_report.single_run(scenario, fig, result, vision, ff, wall,
                                              identification_for(scenario, params)))
        doc = run_report.public(runs[0]) if n == 1 else run_report.over_seeds_doc(base, runs)
        if rrd:
            doc["rrd"] = str(rrd)
        if _literal_options(args):
            doc["controller_options"] = _literal_options(args)
        paths = []
        with Outputs(inputs) as out:  # all or nothing
            for finished, path in recordings:
                out.write(path, move_from(finished), "--rrd")
            if args.json:
                out.write(args.json, json_writer(doc), "--json")
            if args.plots:
                rows = run_report.plot_rows(runs)
                paths = plot_loops(rows, args.plots, outputs=out,
                                   controllers=tuple(dict.fromkeys(r["controller"]
                                                                   for r in rows)))
    if n == 1:
        run_report.print_single(base, doc)
    else:
        run_report.print_over_seeds(base, doc)
    if paths:
        print("plots:", ", ".join(str(p) for p in paths))
    if rrd:
        print(f"recording: {rrd}  (open it with: rerun {rrd})")
    if recorder is not None and args.serve_web:
        print("web viewer on http://127.0.0.1:9090 (Ctrl-C to stop)")
        recorder.serve_until_interrupted()
    return 0


def _table(params, args, given: set[str]) -> int:
    base = _scenario(args, given)
    controllers = GRID_CONTROLLERS
    if "controller" in given:
        controllers = tuple(dict.fromkeys(("ff", args.controller)))
    omegas = (args.omega,) if "omega" in given else OMEGAS_RAD_S
    n = args.seeds or TABLE_SEEDS
    seeds = range(args.seed, args.seed + n)
    scenarios = grid_scenarios(controllers, omegas, base.sensor, seeds,
                               base=replace(base, disturbed=False))
    t0 = time.perf_counter()
    rows = run_grid(scenarios, params, processes=args.processes,
                    with_trace=args.plots is not None)
    wall = time.perf_counter() - t0
    cells = aggregate(rows)
    idents = [identification_for(s, params) for s in scenarios[:: len(scenarios) // n]]
    doc = run_report.table_doc(cells, rows, controllers, params, base, seeds, idents)
    doc["wall_s"] = wall
    paths = []
    with Outputs(_inputs(args)) as out:  # all or nothing
        if args.json:
            out.write(args.json, json_writer(doc), "--json")
        if args.plots:
            paths = (plot_loops(rows, args.plots, controllers, outputs=out)
                     + plot_error_distributions(rows, args.plots, outputs=out))
    run_report.print_table(cells, controllers, len(rows), wall, base, seeds)
    if paths:
        print("plots:", ", ".join(str(p) for p in paths))
    return 0


def _faults(params, args, given: set[str]) -> int:
    """The fault campaign (fault_campaign.run_campaign) on the run's scenario."""
    from irtrack.closedloop.experiments.fault_campaign import format_table, run_campaign

    base = _with_disturbance(_scenario(args, given), args, given)
    names = None if args.faults == "all" else [n.strip() for n in args.faults.split(",")]
    t0 = time.perf_counter()
    doc = run_campaign(base, params, names, processes=args.processes)
    doc["wall_s"] = time.perf_counter() - t0
    print(format_table(doc))
    print(f"\n{len(doc['faults'])} faults + the nominal case in {doc['wall_s']:.0f} s")
    if args.json:
        write_json(args.json, doc, "--json", _inputs(args))
    return 0


def _identification(params, args) -> int:
    scenario = Scenario(sensor=args.sensor, seed=args.seed, render=args.render,
                        calibration=str(args.calibration or ""),
                        latency_model=args.latency_model,
                        frames=args.frames)
    sensor = SENSORS[scenario.sensor](setup_scenario(scenario), params)
    frames = args.frames if args.frames != "auto" else (
        "newest" if scenario.sensor == "vision" else "every")
    res = run_identification(params, duration_s=args.duration_s or 20.0, seed=args.seed,
                             sensor=sensor, frames=frames)
    doc = run_report.identification_doc(res, scenario.sensor)
    run_report.print_identification(doc)
    if args.json:
        write_json(args.json, doc, "--json", _inputs(args))
    return 0


def _literal_options(args) -> dict:
    """imndi-paper's multi-rate and kd options given on the command line (ImndiConfig)."""
    names = {"host_rate_hz": args.host_rate_hz, "rls_on": args.rls_on, "kd_form": args.kd_form}
    return {k: v for k, v in names.items() if v is not None}


def _why_literal(params, args) -> int:
    scenario = Scenario(sensor=args.sensor, seed=args.seed, render=args.render,
                        calibration=str(args.calibration or ""),
                        latency_model=args.latency_model)
    rows = analyse_literal(args.omega, seed=args.seed, params=params, base=scenario)
    run_report.print_literal(rows)
    from irtrack.closedloop.sweep import multirate

    stability = multirate.stability_rows()
    variants = multirate.variant_rows(args.omega, args.seed, args.sensor)
    print()
    print(multirate.format_report(stability, variants))
    if args.json:
        write_json(args.json, {"sensor": args.sensor, "rows": rows, "stability": stability,
                               "multirate": variants}, "--json", _inputs(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
