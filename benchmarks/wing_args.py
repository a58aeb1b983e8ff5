"""Options the whole-wing benchmarks share: comma-separated run seeds and shapes (a bad value
is refused in one line naming what is expected, exit status 2)."""

from __future__ import annotations

import argparse

from irtrack.closedloop.wing.scenario import SHAPES


def seed_list(text: str) -> list[int]:
    """'100,101,102' -> [100, 101, 102]."""
    try:
        return [int(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, found {text!r}") from None


def shape_list(text: str) -> list[str]:
    """'step,twist' -> ['step', 'twist'], each one of SHAPES."""
    shapes = text.split(",")
    if not set(shapes) <= set(SHAPES):
        raise argparse.ArgumentTypeError(
            f"expected a comma-separated list of {', '.join(SHAPES)}, found {text!r}")
    return shapes


def add_seeds(parser: argparse.ArgumentParser, default: str) -> None:
    """--seeds: the run and set-up seeds, a seed_list."""
    parser.add_argument("--seeds", type=seed_list, default=default,
                        help="comma-separated run and set-up seeds (>= 100: not the table's)")


def add_shapes(parser: argparse.ArgumentParser, default: str) -> None:
    """--shapes: the shapes to run, a shape_list."""
    parser.add_argument("--shapes", type=shape_list, default=default,
                        help=f"comma-separated of {SHAPES}")
