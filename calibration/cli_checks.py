"""irtrack-calibrate's options and CSV inputs checked before any work: numbers in range,
options that do not apply to --demo, CSV files that are text, sightings that are pixels.
Each problem is one OptionError line naming the option or file and the fix."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calibration.sightings import Sightings
from irtrack.records.errors import IrtrackError
from irtrack.records.file_safety import read_text

MAX_PIXEL = 1e5  # a sighting, focal length or image side beyond this is not a camera's
MAX_NOISE_PX = 10.0  # centroid noise
MAX_SIGMA_MM = 10.0  # wand length or survey sigma


class OptionError(IrtrackError):
    """An option out of range, or a CSV input that cannot be a sightings file."""


def check_numbers(args) -> None:
    """Numeric options in range (one line each), before any work."""
    checks = [
        ("--seed", args.seed, args.seed >= 0, "an integer >= 0"),
        ("--demo-noise-px", args.demo_noise_px,
         np.isfinite(args.demo_noise_px) and 0 <= args.demo_noise_px <= 10, "0 to 10 px"),
        ("--demo-frames", args.demo_frames, 1 <= args.demo_frames <= 100_000, "1 to 100000"),
        ("--demo-cameras", args.demo_cameras, 2 <= args.demo_cameras <= 64, "2 to 64"),
        ("--min-shared", args.min_shared, args.min_shared >= 1, "an integer >= 1"),
        ("--max-frames", args.max_frames, args.max_frames is None or args.max_frames >= 1,
         "an integer >= 1"),
        ("--outlier-px", args.outlier_px, args.outlier_px is None or (
            np.isfinite(args.outlier_px) and args.outlier_px > 0), "a number of px > 0"),
    ]
    for flag, value, ok, expected in checks:
        if not ok:
            raise OptionError(f"{flag} {value}: expected {expected}")
    _check_upper_bounds(args)
    if args.demo:
        ignored = [f for f, v in (("--initial", args.initial), ("--focal-px", args.focal_px),
                                  ("--image-size", args.image_size), ("--ground", args.ground),
                                  ("--scene", args.scene), ("--triad", args.triad),
                                  ("--max-frames", args.max_frames)) if v]
        if ignored:
            raise OptionError(f"{ignored[0]} does not apply to --demo (it makes its own rig,"
                              " wand and ground square); drop it")


def _check_upper_bounds(args) -> None:
    """Values no camera or wand has (their lower bounds are cli.py's to check)."""
    for flag, value, high, unit in (("--noise-px", args.noise_px, MAX_NOISE_PX, "px"),
                                    ("--wand-sigma-mm", args.wand_sigma_mm, MAX_SIGMA_MM, "mm"),
                                    ("--target-sigma-mm", args.target_sigma_mm, MAX_SIGMA_MM,
                                     "mm")):
        if value is not None and np.isfinite(value) and value > high:
            raise OptionError(f"{flag} {value:g}: expected at most {high:g} {unit}")
    if args.focal_px not in (None, "auto"):
        try:
            f = float(args.focal_px)
        except ValueError:
            f = None  # cli.py says what is wrong with it
        if f is not None and np.isfinite(f) and f > MAX_PIXEL:
            raise OptionError(f"--focal-px {args.focal_px}: expected at most {MAX_PIXEL:g} px")
    if args.image_size:
        try:
            sides = [int(v) for v in args.image_size.lower().split("x")]
        except ValueError:
            sides = []  # cli.py says what is wrong with it
        if any(v > MAX_PIXEL for v in sides):
            raise OptionError(f"--image-size {args.image_size}: at most {MAX_PIXEL:g} px a"
                              " side")


def check_csv_inputs(args) -> None:
    """Every CSV input a regular file of readable UTF-8 text (a binary file, a folder, a
    device such as /dev/zero or a FIFO is one line, not a traceback or a hang)."""
    for flag, path in (("--detections", args.detections), ("--ground", args.ground),
                       ("--triad", args.triad), ("--target", args.target)):
        if path and Path(path).exists():  # a missing one: the reader's own message
            read_text(path, f"{flag} CSV", OptionError, "give the sightings CSV")


def check_pixels(sightings: Sightings, where: str) -> None:
    """No sighting absurdly far from any image (|u|, |v| > MAX_PIXEL)."""
    uv = np.abs(sightings.uv_px)
    if np.any(uv[np.isfinite(uv)] > MAX_PIXEL):
        raise OptionError(f"{where}: pixel coordinates up to {np.nanmax(uv):.3g} px; a"
                          " sighting lies on the image (u, v in px): correct the file")
