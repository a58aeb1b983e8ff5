"""irtrack-bodies: create rigid-body marker sets and check that they can be told apart.

    irtrack-bodies create --frames DIR --calibration CAL.toml --box X0,Y0,Z0:X1,Y1,Z1
                          --name NAME --out NAME.toml [--tolerance-mm 1] [--known SETS/]
    irtrack-bodies check SET.toml [SET.toml ...] [--known SETS/]

create: the markers inside the box (world coordinates, mm) of a static capture, averaged
over its frame sets (irtrack.bodies.create), written as a marker set (docs/marker_sets.md)
after the uniqueness test (irtrack.bodies.uniqueness): a symmetric set is refused (exit 2,
nothing written), one too like another set (in --known, default the --out folder's) is
written with a warning naming the markers and distances.
check: the same test on existing sets; exit 1 when a set is refused.
Bad input prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from functools import partial
from pathlib import Path

from irtrack.cli.plumbing import (
    OneLineParser,
    fail,
    interrupt_status,
    interrupt_word,
    loading,
    sigterm_as_interrupt,
)
from irtrack.records.errors import ConfigError, FrameError, IrtrackError, SceneError

with loading("irtrack-bodies"):
    import numpy as np

PROG = "irtrack-bodies"


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description="Create rigid-body marker sets from a static"
                      " capture and check that each is unique (not symmetric, not like another"
                      " set).")
    sub = p.add_subparsers(dest="command", required=True,
                           parser_class=partial(OneLineParser, command=PROG),
                           help="create: a set from a static capture; check: existing sets")
    c = sub.add_parser("create", help="a marker set from the markers inside a box")
    c.add_argument("--frames", type=Path, required=True,
                   help="static capture, dataset folder <dir>/<camera>/<frame>.png")
    c.add_argument("--calibration", type=Path, required=True,
                   help="rig calibration TOML (anipose layout)")
    c.add_argument("--box", required=True, metavar="X0,Y0,Z0:X1,Y1,Z1",
                   help="corners of the box holding the body's markers, world mm")
    c.add_argument("--name", required=True, help="the body's name (streamed, in the poses)")
    c.add_argument("--out", type=Path, required=True, help="marker-set file to write")
    c.add_argument("--tolerance-mm", type=float, default=1.0,
                   help="how far each marker may sit from its place [mm] (default 1)")
    c.add_argument("--known", type=Path, default=None, metavar="DIR",
                   help="folder of the other sets to compare with (default: --out's folder)")
    k = sub.add_parser("check", help="the uniqueness test of existing marker sets")
    k.add_argument("sets", type=Path, nargs="+", metavar="SET.toml", help="marker-set files")
    k.add_argument("--known", type=Path, default=None, metavar="DIR",
                   help="folder of other sets to compare with as well")
    return p


def _known(folder: Path | None, exclude: set[Path]) -> list:
    from irtrack.records.marker_set import MarkerSet

    if folder is None or not folder.is_dir():
        return []
    return [MarkerSet.load(p) for p in sorted(folder.glob("*.toml"))
            if p.resolve() not in exclude]


def create(args) -> int:
    from tqdm import tqdm

    from irtrack.bodies.create import create_set, parse_box
    from irtrack.bodies.points import PointFinder
    from irtrack.bodies.uniqueness import check_set
    from irtrack.cli.track import check_cameras
    from irtrack.io.framesource import FrameSource
    from irtrack.records.file_safety import check_output
    from irtrack.records.rig import Rig

    box = parse_box(args.box)
    if not (np.isfinite(args.tolerance_mm) and 0 < args.tolerance_mm <= 50):
        raise ConfigError(f"--tolerance-mm {args.tolerance_mm:g}: expected > 0 and <= 50 mm,"
                          " e.g. --tolerance-mm 1")
    if not args.name.strip():
        raise ConfigError("--name is empty; give the body a name, e.g. --name drone_a")
    check_output(args.out, "--out", [args.calibration])
    if Path(args.frames).resolve() in args.out.resolve().parents:
        raise ConfigError(f"--out {args.out} lies inside the frames folder {args.frames};"
                          " write the set elsewhere")
    known = _known(args.known or args.out.parent, {args.out.resolve()})
    source = FrameSource(args.frames)
    rig = Rig.load(args.calibration)
    names = check_cameras(rig, source)
    if len(names) < 2:
        raise FrameError(f"only {len(names)} camera ({names}) of the calibration has frames;"
                         " triangulation needs >= 2")
    rig = rig.subset(names)
    finder = PointFinder(rig)
    points = []
    for frame in tqdm(source.frames, desc=PROG, unit="set", leave=False,
                      disable=not sys.stderr.isatty()):
        images = {k: v for k, v in source.read_set(frame).items() if k in names}
        points.append(finder.find(images).points_world_mm)
    cap = create_set(points, box, args.name, args.tolerance_mm)
    report = check_set(cap.marker_set, known)
    print(f"{PROG}: {len(cap.marker_set)} markers of '{args.name}' averaged over"
          f" {cap.frames_used} of {cap.frames_seen} frame sets")
    print(f"  {'marker':8s} {'x_mm':>9s} {'y_mm':>9s} {'z_mm':>9s} {'spread_mm':>10s}")
    for n, p, sp in zip(cap.marker_set.names, cap.world_mm, cap.spread_mm, strict=True):
        print(f"  {n:8s} {p[0]:9.3f} {p[1]:9.3f} {p[2]:9.3f} {sp:10.4f}")
    if report.refused:
        raise SceneError(f"'{args.name}' not written, symmetric (pose ambiguous):"
                         f" {report.symmetric[0]}")
    for line in report.similar:
        warnings.warn(f"'{args.name}' {line}", stacklevel=2)
    cap.marker_set.save(args.out, [args.calibration])
    print(f"{PROG}: wrote {args.out}")
    return 0


def check(args) -> int:
    from irtrack.bodies.uniqueness import check_sets
    from irtrack.records.marker_set import MarkerSet

    sets = [MarkerSet.load(p) for p in args.sets]
    known = _known(args.known, {p.resolve() for p in args.sets})
    reports = check_sets(sets, known)
    for r in reports:
        for line in r.lines():
            print(line)
    return 1 if any(r.refused for r in reports) else 0


def main(argv: list[str] | None = None) -> int:
    with warnings.catch_warnings(record=True) as caught:  # each warning as one line
        warnings.simplefilter("always")
        try:
            with sigterm_as_interrupt():
                return _main(argv)
        except KeyboardInterrupt as exc:
            print(f"{PROG}: {interrupt_word(exc)}; nothing was written", file=sys.stderr)
            return interrupt_status(exc)
        finally:
            for w in caught:
                print(f"{PROG}: warning: {w.message}", file=sys.stderr)


def _main(argv: list[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--box" in argv[:-1]:  # a box corner starts with '-': its value, not an option
        i = argv.index("--box")
        argv[i : i + 2] = [f"--box={argv[i + 1]}"]
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        return create(args) if args.command == "create" else check(args)
    except IrtrackError as exc:
        return fail(PROG, str(exc))
    except OSError as exc:
        return fail(PROG, f"cannot read {exc.filename or 'an input'}: {exc.strerror or exc};"
                    " check the path and its permissions")


if __name__ == "__main__":
    sys.exit(main())
