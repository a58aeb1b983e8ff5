"""irtrack-run: the morphing wing in closed loop through the cameras (Sun et al. 2022).

    irtrack-run                                   the SPEC scenario: IM-NDI, omega 3 rad/s,
                                                  A 4 mm, disturbance in the middle third,
                                                  vision in the loop, runs/<time>.rrd
    irtrack-run --controller ff --omega 9 --disturbance on --json out.json
    irtrack-run --table [--sensor vision|model] [--json out.json] [--plots DIR]
    irtrack-run --identification                  the open-loop identification run

Bad input (unknown controller or sensor, a TOML with an unknown key, a calibration
that does not match the rig) prints one line and exits 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from controller import improvement_percent
from controller.errors import ControllerError
from irtrack.cli import run_natnet
from irtrack.closedloop import natnet_sensor  # noqa: F401 - registers the sensor "natnet"
from irtrack.closedloop.cases import run_case, steady_trace
from irtrack.closedloop.factories import CONTROLLER_LABELS, CONTROLLERS, SENSORS
from irtrack.closedloop.grid import grid_scenarios, run_grid
from irtrack.closedloop.identification import run_identification
from irtrack.closedloop.literal import analyse_literal
from irtrack.closedloop.plots import plot_error_distributions, plot_loops
from irtrack.closedloop.runner import run_vision_case
from irtrack.closedloop.scenario import Scenario
from irtrack.closedloop.tables import PAPER_TABLE_I, PAPER_TABLE_II, format_tables
from irtrack.errors import IrtrackError
from synthetic_data.plant import PlantParams

AUTO_RRD = Path("runs/<time>.rrd")  # stands for runs/<YYYYmmdd-HHMMSS>.rrd


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="irtrack-run",
        description="Closed-loop tracking of the morphing wing: FF, IM-NDI and baselines "
        "(Sun et al. 2022, Tables I-II) in simulation.",
    )
    p.add_argument("--table", action="store_true",
                   help="run the paper's grid (every controller x omega x disturbed)")
    p.add_argument("--json", type=Path, metavar="PATH", help="write the figures as JSON")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write PNG figures into DIR")
    p.add_argument("--controller", default="imndi",
                   help="ff, imndi (recommended), imndi-paper (literal eq. 23), indi, pid")
    p.add_argument("--omega", type=float, default=3.0, help="reference angular frequency, rad/s")
    p.add_argument("--amplitude-mm", type=float, default=4.0, help="reference amplitude, mm")
    p.add_argument("--disturbance", nargs="?", const="on", default="middle",
                   choices=("middle", "on", "off"),
                   help="modules 1 and 3 driven open loop (the paper's disturbance): 'middle' "
                   "= during the middle third of the run (default), 'on' (or the bare flag) = "
                   "from 4 s to the end as in the paper's Table II, 'off'")
    p.add_argument("--duration-s", type=float, default=None,
                   help="run length, s (default: settle 6 s + max(4 cycles, 4 s))")
    p.add_argument("--seed", type=int, default=0, help="seed of noise and exploration")
    p.add_argument("--sensor", default="vision",
                   help="vision (render, detect, reconstruct: default), model (measurement "
                   "model: z + 0.05 mm noise, 6 ms delay) or natnet (a NatNet stream, in real "
                   "time: see --natnet-server, --servo-link)")
    p.add_argument("--render", default="object", choices=("object", "grayscale"),
                   help="vision: object-mode tiles (fast, default) or whole grey frames")
    p.add_argument("--frames", default="auto", choices=("auto", "every", "newest"),
                   help="frames the host measures: every 250 FPS frame, or the newest one "
                   "ready at each 60 Hz link tick (latest-frame-wins); auto = newest for "
                   "vision, every for the model")
    p.add_argument("--calibration", type=Path, metavar="CAL.toml",
                   help="vision: the rig the tracker uses (from irtrack-calibrate); default "
                   "the true rig")
    p.add_argument("--latency-model", action="store_true",
                   help="vision: host processing drawn from 5-7 ms (the paper's) instead of "
                   "the measured host time; makes runs repeatable")
    p.add_argument("--dark-camera", metavar="NAME@T",
                   help="vision: camera NAME delivers black frames from T seconds on")
    p.add_argument("--rrd", nargs="?", const=AUTO_RRD, type=Path, metavar="PATH",
                   help="write a Rerun recording (the bare flag: runs/<time>.rrd); the run "
                   "without any argument records there by default, scripted runs only when "
                   "asked, so that sweeps do not fill the disk")
    p.add_argument("--spawn", action="store_true", help="stream to a Rerun viewer on this machine")
    p.add_argument("--serve-web", action="store_true",
                   help="serve a Rerun web viewer on 127.0.0.1:9090 until Ctrl-C")
    p.add_argument("--compare-ff", action="store_true",
                   help="also run FF on the same case and print the improvement (default "
                   "with --sensor model)")
    p.add_argument("--plant", type=Path, metavar="TOML",
                   help="plant parameters (plant.toml layout)")
    p.add_argument("--scenario", type=Path, metavar="TOML",
                   help="scenario TOML (keys: the fields of "
                   "irtrack.closedloop.scenario.Scenario)")
    p.add_argument("--processes", type=int, default=None, help="worker processes for --table")
    p.add_argument("--identification", action="store_true",
                   help="run the open-loop identification experiment and print its error")
    p.add_argument("--why-literal", action="store_true",
                   help="measure why the literal eq. (23) falls short (G11, limit cycle, ...)")
    run_natnet.add_arguments(p)
    return p


def _finite(obj):
    """NaN/inf -> None recursively, so that the JSON is standard (NaN = no value)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, float | np.floating) and not np.isfinite(obj):
        return None
    if isinstance(obj, np.floating):
        return float(obj)
    return obj


def _fail(message: str) -> int:
    print(f"irtrack-run: {message}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    if not argv:  # the built-in scenario: record it
        args.rrd = AUTO_RRD
    if args.controller not in CONTROLLERS:
        return _fail(f"unknown controller '{args.controller}'; expected one of "
                     f"{', '.join(sorted(CONTROLLERS))}")
    if args.sensor not in SENSORS:
        return _fail(f"unknown sensor '{args.sensor}'; expected one of "
                     f"{', '.join(sorted(SENSORS))}")
    try:
        params = PlantParams.from_toml(args.plant) if args.plant else PlantParams.from_toml()
        if args.identification:
            return _identification(params, args)
        if args.why_literal:
            rows = analyse_literal(args.omega, seed=args.seed, params=params)
            for row in rows:
                print(json.dumps(_finite(row)))
            if args.json:
                args.json.write_text(json.dumps(_finite({"rows": rows}), indent=2))
            return 0
        if args.table:
            return _table(params, args)
        return _single(params, args)
    except (IrtrackError, ControllerError) as exc:
        return _fail(str(exc))


def _scenario(args):
    """The Scenario of a single run: from --scenario TOML, else from the options."""
    if args.scenario:
        return Scenario.from_toml(args.scenario)
    fields = dict(controller=args.controller, omega_rad_s=args.omega,
                  amplitude_mm=args.amplitude_mm, duration_s=args.duration_s,
                  sensor=args.sensor, seed=args.seed, render=args.render, frames=args.frames,
                  calibration=str(args.calibration or ""), latency_model=args.latency_model)
    if args.dark_camera:
        name, _, at = args.dark_camera.partition("@")
        try:
            fields.update(dark_camera=name, dark_at_s=float(at or 0.0))
        except ValueError:
            raise IrtrackError(f"--dark-camera expects NAME@SECONDS, found"
                               f" {args.dark_camera!r}") from None
    scenario = Scenario(**fields)
    if args.disturbance == "on":
        scenario = replace(scenario, disturbed=True)
    elif args.disturbance == "middle":
        third = scenario.total_s / 3
        scenario = replace(scenario, disturbed=True, disturbance_on_s=third,
                           disturbance_off_s=2 * third)
    return scenario


def _single(params, args) -> int:
    scenario = _scenario(args)
    if scenario.sensor == "natnet":
        return run_natnet.run(args, params, scenario)
    vision = recorder = None
    rrd = None
    t0 = time.perf_counter()
    if scenario.sensor == "vision":
        rrd = args.rrd
        if rrd == AUTO_RRD:
            rrd = Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}.rrd"
        fig, vision, result, recorder = run_vision_case(
            scenario, params, rrd=rrd, spawn=args.spawn, serve_web=args.serve_web)
    else:
        fig, result = run_case(scenario, params)
    wall = time.perf_counter() - t0
    ff = None
    if scenario.controller != "ff" and (args.compare_ff or scenario.sensor == "model"):
        ff, _ = run_case(replace(scenario, controller="ff"), params)
    print(f"{CONTROLLER_LABELS[scenario.controller]}")
    window = (f"disturbed {scenario.disturbance_on_s:.1f}-"
              f"{min(scenario.disturbance_off_s, scenario.total_s):.1f} s"
              if scenario.disturbed else "undisturbed")
    print(f"omega {scenario.omega_rad_s:g} rad/s, A {scenario.amplitude_mm:g} mm, {window}, "
          f"sensor {scenario.sensor}, seed {scenario.seed}, {scenario.total_s:.1f} s simulated "
          f"in {wall:.1f} s")
    print(f"W_b {fig.W_b_mm:.3f} mm   L_b {fig.L_b_mm:.3f} mm (ideal "
          f"{2 * np.sqrt(2) * scenario.amplitude_mm:.3f})   RMS {fig.rms_mm:.3f} mm")
    if ff is not None:
        print(f"FF on the same case: RMS {ff.rms_mm:.3f} mm -> improvement "
              f"{improvement_percent(ff.rms_mm, fig.rms_mm):.1f} %")
    print(f"measurement age at control time: mean {1e3 * fig.mean_age_s:.2f} ms, max "
          f"{1e3 * fig.max_age_s:.2f} ms; processing {1e3 * fig.mean_processing_s:.2f} ms")
    out = fig.as_dict()
    if vision is not None:
        _print_vision(vision)
        out.update(asdict(vision))
        out["rrd"] = str(rrd) if rrd else None
    if ff is not None:
        out["ff_rms_mm"] = ff.rms_mm
    out["timing"] = result.timing
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(_finite(out), indent=2))
    if args.plots:
        row = dict(out, _trace=steady_trace(scenario, result))
        rows = [row]
        if ff is not None:
            rows.append(dict(ff.as_dict()))
        paths = plot_loops(rows, args.plots, controllers=(scenario.controller,))
        print("plots:", ", ".join(str(p) for p in paths))
    if rrd:
        print(f"recording: {rrd}  (open it with: rerun {rrd})")
    if recorder is not None and args.serve_web:
        print("web viewer on http://127.0.0.1:9090 (Ctrl-C to stop)")
        recorder.serve_until_interrupted()
    return 0


def _print_vision(v) -> None:
    """The vision part of the summary table."""
    d = v.delay_ms
    rows = [
        ("real-time factor (sim s / wall s)", f"{v.rtf:.2f}"),
        ("host latency images -> z, P50 / P99", f"{v.latency_ms_p50:.2f} / "
                                                 f"{v.latency_ms_p99:.2f} ms"),
        ("vision z error vs truth (RMS, all / controlled)",
         f"{v.measurement_rms_error_mm:.4f} / {v.measurement_rms_error_controlled_mm:.4f} mm"),
        ("markers labeled per frame set", f"{100 * v.labeled_fraction:.2f} %"),
        ("mean reprojection error", f"{v.mean_reprojection_px:.3f} px"),
        ("delay: exposure midpoint -> end", f"{d['exposure_midpoint']:.2f} ms"),
        ("delay: camera transfer", f"{d['transfer']:.2f} ms"),
        ("delay: host processing (P50)", f"{d['processing_p50']:.2f} ms"),
        ("link period (ZOH)", f"{d['link_period']:.2f} ms"),
    ]
    width = max(len(k) for k, _ in rows)
    for k, val in rows:
        print(f"  {k:<{width}}  {val}")


def _table(params, args) -> int:
    scenarios = grid_scenarios(sensor=args.sensor, seed=args.seed)
    if args.duration_s is not None:
        scenarios = [replace(s, duration_s=args.duration_s) for s in scenarios]
    t0 = time.perf_counter()
    grid = run_grid(scenarios, params, processes=args.processes,
                       with_trace=args.plots is not None)
    wall = time.perf_counter() - t0
    print(format_tables(grid))
    print(f"\n{len(grid)} runs in {wall:.0f} s (sensor {args.sensor}, seed {args.seed})")
    if args.plots:
        paths = plot_loops(grid, args.plots) + plot_error_distributions(grid, args.plots)
        print("plots:", ", ".join(str(p) for p in paths))
    if args.json:
        clean = [{k: v for k, v in r.items() if not k.startswith("_")} for r in grid]
        doc = {
            "grid": clean,
            "controllers": CONTROLLER_LABELS,
            "paper": {
                "table_I": PAPER_TABLE_I,
                "table_II": [
                    {"omega": w, "disturbed": d, "ff": v[0], "imndi": v[1], "improvement": v[2]}
                    for (w, d), v in PAPER_TABLE_II.items()
                ],
            },
            "plant": params.__dict__,
            "sensor": args.sensor,
            "seed": args.seed,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(_finite(doc), indent=2))
    return 0


def _identification(params, args) -> int:
    res = run_identification(params, seed=args.seed)
    print("open-loop identification: 20 deg, omega swept 0.2 pi -> 4 pi rad/s over 20 s, "
          "RLS (N=50, gamma=0.99995, Cov0=1e3 I) on at 1.5 s")
    for t0, t1 in ((1.5, 3.0), (3.0, 5.0), (5.0, 10.0), (10.0, 15.0), (15.0, 20.0)):
        print(f"  RMS one-step prediction error {t0:4.1f}-{t1:4.1f} s: "
              f"{res.rms_error_mm(t0, t1):.4f} mm")
    if args.json:
        args.json.write_text(json.dumps({
            "identify_on_s": res.identify_on_s,
            "windows": [{"t0_s": a, "t1_s": b, "rms_eps_mm": res.rms_error_mm(a, b)}
                        for a, b in ((1.5, 3.0), (3.0, 5.0), (5.0, 10.0), (10.0, 15.0),
                                     (15.0, 20.0))],
        }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
