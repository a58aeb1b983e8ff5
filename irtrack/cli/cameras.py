"""irtrack-cameras: live cameras, listed, made into a rig file, checked and recorded.

    irtrack-cameras list [--json]
    irtrack-cameras rig --emulate DATASET --out cameras.toml
    irtrack-cameras rig --plant [sim|udp://HOST:PORT] --out plant.toml
    irtrack-cameras check --rig cameras.toml [--seconds 1] [--thumbnails DIR] [--rrd R.rrd]
    irtrack-cameras record --rig cameras.toml --frames N --out DIR [--json S.json]
    irtrack-cameras node --rig cameras.toml --camera NAME --to HOST:PORT

Bad input prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from functools import partial
from pathlib import Path

from irtrack.cli.plumbing import OneLineParser, fail, loading, run_command
from irtrack.io.files import write_json
from irtrack.records.errors import ConfigError, IrtrackError, OutputError
from irtrack.records.file_safety import check_output

with loading("irtrack-cameras"):
    import numpy as np

PROG = "irtrack-cameras"
LISTED = ("pylon", "opencv")  # backends that discover devices


def _positive(kind):
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (np.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{text!r}: expected a number > 0")
        return v
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description="Live cameras: list devices, write a rig file,"
                      " check and record a rig, run a camera node.")
    sub = p.add_subparsers(dest="command", required=True,
                           parser_class=partial(OneLineParser, command=PROG),
                           help="list | rig | check | record | node (each has --help)")
    s = sub.add_parser("list", help="devices every installed backend sees")
    s.add_argument("--json", action="store_true", help="print the list as JSON")
    s = sub.add_parser("rig", help="write a rig file")
    kind = s.add_mutually_exclusive_group(required=True)
    kind.add_argument("--emulate", type=Path, metavar="DATASET",
                      help="pylon emulated cameras playing DATASET's frames, one per camera"
                           " (set PYLON_CAMEMU to at least the camera count)")
    kind.add_argument("--plant", nargs="?", const="sim", metavar="sim|udp://HOST:PORT",
                      help="the hardware-in-the-loop plant's simulated cameras, driven by the"
                           " servo link 'sim' of irtrack-run (the bare flag) or by servo lines"
                           " on a UDP port; also writes OUT's .calibration.toml and"
                           " .scene.toml (irtrack-run --sensor cameras)")
    s.add_argument("--out", type=Path, required=True, help="the rig file to write (TOML)")
    s = sub.add_parser("check", help="grab a while from every camera and report")
    s.add_argument("--rig", type=Path, required=True, help="rig file cameras.toml")
    s.add_argument("--seconds", type=_positive(float), default=1.0,
                   help="how long to grab [s] (default 1)")
    s.add_argument("--thumbnails", type=Path, default=Path("camera-check"),
                   help="folder for one PNG thumbnail per camera (default camera-check)")
    s.add_argument("--rrd", type=Path, help="also the thumbnails as a Rerun recording")
    s.add_argument("--json", type=Path, help="the report as JSON")
    s = sub.add_parser("record", help="record a dataset folder irtrack-track --frames reads")
    s.add_argument("--rig", type=Path, required=True, help="rig file cameras.toml")
    s.add_argument("--frames", type=_positive(int), required=True, help="frame sets to record")
    s.add_argument("--out", type=Path, required=True, help="new (or empty) dataset folder")
    s.add_argument("--json", type=Path, help="summary JSON (per camera frames, drops, rate)")
    s.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    _priority(s)
    s = sub.add_parser("node", help="detect on this host and send 2-D detections over UDP")
    s.add_argument("--rig", type=Path, required=True, help="rig file cameras.toml")
    s.add_argument("--camera", required=True, help="the rig file's camera(s) on this host,"
                   " comma-separated (e.g. cam0,cam1)")
    s.add_argument("--to", required=True, metavar="HOST:PORT", help="the tracker's address")
    s.add_argument("--frames-max", type=_positive(int), help="stop after this many frames")
    _priority(s)
    return p


def _priority(parser) -> None:
    parser.add_argument("--priority", choices=("normal", "realtime"), default="normal",
                        help="grab threads at normal priority (default), or 'realtime' ="
                             " SCHED_FIFO 1 where allowed (else one line says so and the run"
                             " goes on)")


def _note_priority(live) -> None:
    if live.priority_note:
        print(f"{PROG}: warning: {live.priority_note}", file=sys.stderr)


def cmd_list(args) -> int:
    from irtrack.cameras.backend import BackendMissing, list_devices

    found, missing = [], {}
    for backend in LISTED:
        try:
            found += list_devices(backend)
        except BackendMissing as exc:
            missing[backend] = str(exc)
    if args.json:
        print(json.dumps({"devices": [d.__dict__ for d in found], "missing": missing}, indent=2))
        return 0
    print(f"{'backend':8} {'model':24} serial / index")
    for d in found:
        print(f"{d.backend:8} {d.model:24} {d.serial}")
    for backend, why in missing.items():
        print(f"{backend:8} (not installed) {why}")
    if not found:
        print("no devices (set PYLON_CAMEMU=N for N emulated Basler cameras)")
    return 0


def cmd_rig(args) -> int:
    from irtrack.cameras.emulate import emulated_rig

    check_output(args.out, "--out")
    if args.plant is not None:
        return _plant_rig(args)
    rig = emulated_rig(args.emulate, args.out)
    rig.save(args.out)
    print(f"{PROG}: {len(rig.cameras)} emulated cameras playing {args.emulate} -> {args.out}")
    return 0


def _plant_rig(args) -> int:
    from irtrack.closedloop.realtime.plant_cameras import PlantFeed, plant_rig
    from irtrack.io.files import Outputs

    PlantFeed.check_device(args.plant)
    rig, calibration, scene = plant_rig(args.out, args.plant)
    paths = [args.out.with_suffix(f".{k}.toml") for k in ("calibration", "scene")]
    for path, option in zip(paths, ("calibration", "scene"), strict=True):
        check_output(path, f"--out's {option}")
    with Outputs([]) as out:  # all or nothing
        out.write(args.out, lambda tmp: rig.save(tmp), "--out")
        out.write(paths[0], calibration.writer(), "--out")
        out.write(paths[1], lambda tmp: scene.save(tmp), "--out")
    print(f"{PROG}: {len(rig.cameras)} cameras of the simulated plant ({args.plant}) ->"
          f" {args.out}; calibration {paths[0]}, scene {paths[1]}")
    return 0


def cmd_record(args) -> int:
    from irtrack.cameras.live import LiveRig
    from irtrack.cameras.record import check_record_folder, record
    from irtrack.cameras.rig_file import RigFile

    check_record_folder(args.out)
    if args.json:
        check_output(args.json, "--json", [args.rig])
        if args.out.resolve() in args.json.resolve().parents:
            raise OutputError(f"--json {args.json} lies inside --out {args.out}; write it"
                              " elsewhere")
    rig = RigFile.load(args.rig)
    with LiveRig(rig, priority=args.priority) as live:
        summary = record(live, args.frames, args.out,
                         progress=not args.quiet and sys.stderr.isatty())
        _note_priority(live)
    summary["priority"] = "normal" if live.priority_note else args.priority
    _finish_record(args, summary)
    return 130 if summary["interrupted"] else 0


def _finish_record(args, summary) -> None:
    if args.json:
        write_json(args.json, summary, "--json")
    if summary["interrupted"]:
        print(f"{PROG}: interrupted; kept the {summary['sets']} frame sets recorded in"
              f" {args.out}", file=sys.stderr)
    if not args.quiet:
        print(_table(summary["cameras"]))
        print(f"{PROG}: {summary['sets']} frame sets -> {args.out}")


def _table(report: dict) -> str:
    lines = [f"{'camera':8} {'frames':>7} {'drops':>6} {'late':>5} {'queue':>6} {'rate_hz':>8}"]
    for cam, r in report.items():
        lines.append(f"{cam:8} {r['frames']:7d} {r['drops']:6d} {r['late']:5d}"
                     f" {r['queue_drops']:6d} {r['rate_hz']:8.1f}")
    return "\n".join(lines)


def cmd_check(args) -> int:
    from irtrack.cameras.check import check_rig
    from irtrack.cameras.rig_file import RigFile

    rig = RigFile.load(args.rig)
    for opt, path in (("--json", args.json), ("--rrd", args.rrd)):
        if path:
            check_output(path, opt, [args.rig])
    report = check_rig(rig, args.seconds, args.thumbnails, args.rrd)
    print(f"{'camera':8} {'rate_hz':>8} {'exposure_us':>12} {'saturated_%':>12} {'blobs':>6}"
          f" {'drops':>6}  thumbnail")
    for cam, r in report["cameras"].items():
        exp = "default" if r["exposure_us"] is None else f"{r['exposure_us']:.0f}"
        print(f"{cam:8} {r['rate_hz']:8.1f} {exp:>12} {100 * r['saturated_share']:12.3f}"
              f" {r['blobs_mean']:6.1f} {r['drops']:6d}  {r['thumbnail']}")
    if args.json:
        write_json(args.json, report, "--json")
    return 0


def cmd_node(args) -> int:
    from irtrack.cameras.nodes import run_node
    from irtrack.cameras.rig_file import RigFile

    host, _, port = args.to.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--to {args.to!r}: expected HOST:PORT, e.g. --to 127.0.0.1:9870")
    rig = RigFile.load(args.rig)
    cameras = [rig.camera(c.strip()).name for c in args.camera.split(",")]
    sent = run_node(rig, cameras, (host, int(port)), args.frames_max, args.priority)
    print(f"{PROG}: node {args.camera}: {sent} frames sent to {args.to}", file=sys.stderr)
    return 0


COMMANDS = {"list": cmd_list, "rig": cmd_rig, "check": cmd_check, "record": cmd_record,
            "node": cmd_node}


def main(argv: list[str] | None = None) -> int:
    return run_command(PROG, lambda: _main(argv), "")


def _main(argv) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        return COMMANDS[args.command](args)
    except IrtrackError as exc:
        return fail(PROG, str(exc))
    except OSError as exc:
        return fail(PROG, f"{exc.filename or 'a file'}: {exc.strerror or exc}; check the path"
                    " and its permissions")


if __name__ == "__main__":
    sys.exit(main())
