"""irtrack-synth: render a synthetic five-camera IR dataset (frames + truth).

    irtrack-synth                          # small default dataset in out/synth
    irtrack-synth --out DIR --scenario morph --frames 100 --seed 3
    irtrack-synth --out DIR --scenario wand --frames 600 --noise high --ghosts
    irtrack-synth --out DIR --scenario bodies --bodies 4 --frames 300
    irtrack-synth --out DIR --optics harsh --optics-off glints --optics-set reflectivity=0.2

Bad input prints one line naming the problem and the fix, and exits with status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

from irtrack.cli.plumbing import OneLineParser, loading, run_command
from irtrack.records.errors import IrtrackError

with loading("irtrack-synth"):  # seconds of imports: Ctrl-C meanwhile is one line too
    from synthetic_data.artefacts import ARTEFACTS, PROFILES, profile
    from synthetic_data.bodies import MAX_BODIES
    from synthetic_data.dataset import DEFAULT_OUT, DatasetConfig, write_dataset
    from synthetic_data.motions import MOTION_SCENARIOS
    from synthetic_data.sensor_model import SensorModel

NOISE_LEVELS = {"none": 0.0, "low": 0.5, "default": 1.0, "high": 2.0}
DEFAULT_GHOST_RATIO = 0.3
# beyond these a dataset is a typo that would fill the memory or the disk
MAX_SIDE_PX = 8192
MAX_CAMERAS = 64
MAX_FRAMES = 100_000
MAX_WAND_MM = 5000.0


def _noise(text: str) -> float:
    if text.lower() in NOISE_LEVELS:
        return NOISE_LEVELS[text.lower()]
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a noise level; use a scale >= 0 or one of"
            f" {', '.join(NOISE_LEVELS)}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text!r}: the noise scale must be >= 0")
    return value


def _resolution(text: str) -> tuple[int, int]:
    """'WIDTHxHEIGHT' -> (width, height) [px]; a single number is refused (which side?)."""
    parts = text.lower().split("x")
    try:
        if len(parts) != 2:
            raise ValueError
        w, h = int(parts[0]), int(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not WIDTHxHEIGHT; give both sides, e.g. 2048x2048") from None
    if max(w, h) > MAX_SIDE_PX:
        raise argparse.ArgumentTypeError(f"{text!r}: at most {MAX_SIDE_PX} px a side, e.g."
                                         " 2048x2048")
    return w, h


def _bounded_int(what: str, high: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
        if value > high:
            raise argparse.ArgumentTypeError(f"{value}: at most {high} {what}")
        return value
    return parse


def _offsets(text: str) -> tuple[float, ...]:
    try:
        offsets = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a list of offsets; use e.g. 0,166,500") from None
    if any(abs(v) > MAX_WAND_MM for v in offsets):
        raise argparse.ArgumentTypeError(f"{text!r}: offsets within +-{MAX_WAND_MM:g} mm, e.g."
                                         " 0,166,500")
    return offsets


def _bump(text: str) -> tuple[str, float, int]:
    """CAM:DEG@FRAME -> (camera, degrees, frame)."""
    name, _, rest = text.partition(":")
    deg, at, frame = rest.partition("@")
    try:
        if not (name and at):
            raise ValueError
        return name, float(deg), int(frame)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not CAM:DEG@FRAME; use e.g. cam2:0.5@250"
                                         ) from None


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="irtrack-synth", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT,
                   help=f"dataset folder to write (default {DEFAULT_OUT})")
    p.add_argument("--frames", type=_bounded_int("frames", MAX_FRAMES), default=10,
                   help=f"number of frames, 1 to {MAX_FRAMES} (default 10; a 5-camera 2048 x"
                   " 2048 frame set takes about 10 MB on disk)")
    p.add_argument("--fps", type=float, default=250.0, help="frame rate [Hz] (default 250)")
    p.add_argument("--seed", type=int, default=0,
                   help="random seed; same seed, same bytes (default 0)")
    p.add_argument("--scenario", default="morph",
                   help=f"what the cameras see: {' | '.join(MOTION_SCENARIOS)} (default morph)")
    p.add_argument("--cameras", type=_bounded_int("cameras", MAX_CAMERAS), default=5,
                   help=f"number of cameras, 2 to {MAX_CAMERAS} (default 5)")
    p.add_argument("--resolution", type=_resolution, default=(2048, 2048), metavar="WxH",
                   help="sensor size WIDTHxHEIGHT [px] (default 2048x2048)")
    p.add_argument("--noise", type=_noise, default=1.0,
                   help="noise scale: 0 = noise-free, 1 = the sensor model's noise, or"
                        f" {'/'.join(NOISE_LEVELS)} (default 1)")
    p.add_argument("--ghosts", type=float, nargs="?", const=DEFAULT_GHOST_RATIO, default=0.0,
                   metavar="RATIO",
                   help="lens ghosts with this fraction of each LED's flux"
                        f" (--ghosts alone: {DEFAULT_GHOST_RATIO}; default none)")
    p.add_argument("--exposure-ms", type=float, default=None,
                   help=f"exposure time [ms] (default {SensorModel().exposure_s * 1e3:g})")
    p.add_argument("--intensity", type=float, default=None,
                   help=f"LED power fraction (default {SensorModel().led_intensity:g})")
    p.add_argument("--sensor", type=Path, default=None,
                   help="TOML file of SensorModel keys overriding the built-in sensor model")
    p.add_argument("--wand-offsets", type=_offsets, default=(0.0, 166.0, 500.0),
                   metavar="MM,MM,MM", help="wand LED offsets along the bar [mm] (default"
                   " 0,166,500)")
    p.add_argument("--ground-frames", type=_bounded_int("ground frames", MAX_FRAMES),
                   default=0, metavar="N",
                   help="wand scenario: N more frames showing only the ground square"
                   " (default 0)")
    p.add_argument("--bodies", type=_bounded_int("bodies", MAX_BODIES), default=None,
                   metavar="N", help="bodies scenario: N rigid bodies (1 to"
                   f" {MAX_BODIES}; default 4)")
    p.add_argument("--optics", default="clean", choices=tuple(PROFILES),
                   help="real-optics artefacts (synthetic_data.artefacts): clean = none,"
                        " lab = a tidy lab, harsh = struts, mirror, glints, saturation,"
                        " gradient, vignetting, hot pixels, a lamp (default clean)")
    p.add_argument("--optics-off", action="append", default=[], metavar="ARTEFACT",
                   help=f"switch one artefact of --optics off: {', '.join(ARTEFACTS)}"
                        " (repeatable; default: none off)")
    p.add_argument("--optics-set", action="append", default=[], metavar="KEY=VALUE",
                   help="change one field of the --optics profile, e.g. glints=3 or"
                        " strut_width_px=2:4 (repeatable; default: the profile as it is)")
    p.add_argument("--blank", action="store_true",
                   help="draw no marker: the rig's static scene alone (with --optics: the lamp,"
                        " hot pixels, struts; input of irtrack-track --mask-from)")
    p.add_argument("--bump", type=_bump, default=None, metavar="CAM:DEG@FRAME",
                   help="turn camera CAM by DEG degrees about its optical centre from frame FRAME"
                        " on (a knock; calibration.toml stays the rig before it, bumped.toml"
                        " the rig after; default none)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing dataset in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    return p


def main(argv: list[str] | None = None) -> int:
    # Ctrl-C or SIGTERM: the partial folder was removed
    return run_command("irtrack-synth", lambda: _main(argv), "; nothing was written")


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.scenario not in MOTION_SCENARIOS:
        parser.error(f"--scenario {args.scenario!r} is unknown; choose one of"
                     f" {', '.join(MOTION_SCENARIOS)}")
    if args.bodies is not None and args.scenario != "bodies":
        parser.error(f"--bodies {args.bodies}: only the bodies scenario has rigid bodies; add"
                     " --scenario bodies or drop --bodies")
    if args.bodies is not None and args.bodies < 1:
        parser.error(f"--bodies {args.bodies}: expected 1 to {MAX_BODIES} bodies")
    try:
        sensor = SensorModel.load(args.sensor) if args.sensor else SensorModel()
        changes = {}
        if args.exposure_ms is not None:
            changes["exposure_s"] = args.exposure_ms * 1e-3
        if args.intensity is not None:
            changes["led_intensity"] = args.intensity
        if args.ghosts:
            changes["ghost_ratio"] = args.ghosts
        if not 0 <= args.ghosts <= 1:
            parser.error(f"--ghosts {args.ghosts:g}: the ghost ratio (a fraction of the LED's"
                         " flux) must be 0 to 1, e.g. --ghosts 0.3")
        sensor = replace(sensor, **changes) if changes else sensor
        overrides = {}
        for item in args.optics_set:
            key, eq, value = item.partition("=")
            if not eq:
                parser.error(f"--optics-set {item!r}: expected KEY=VALUE, e.g. glints=3")
            overrides[key.strip()] = value.strip()
        optics = profile(args.optics, overrides, tuple(args.optics_off))
        config = DatasetConfig(
            out_dir=args.out, n_frames=args.frames, fps=args.fps, seed=args.seed,
            scenario=args.scenario, n_cameras=args.cameras, resolution=args.resolution,
            noise_scale=args.noise, sensor=sensor, wand_offsets_mm=args.wand_offsets,
            ground_frames=args.ground_frames, force=args.force, optics_name=args.optics,
            optics=optics, blank=args.blank, bump=args.bump,
            n_bodies=4 if args.bodies is None else args.bodies,
        )
        summary = write_dataset(config, progress=not args.quiet and sys.stderr.isatty())
    except IrtrackError as exc:
        parser.error(str(exc))
    except OSError as exc:
        parser.error(f"cannot write {exc.filename or args.out}: {exc.strerror or exc}; choose"
                     " another --out")
    if not args.quiet:
        print(summary.text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
