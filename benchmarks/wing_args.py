"""Options the whole-wing benchmarks share: comma-separated run seeds and shapes, as argparse
types (a bad value is refused in one line naming what is expected, exit status 2)."""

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
