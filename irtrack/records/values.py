"""Checking the values read from input files (TOML tables, CSV cells) before they are used.

TOML gives ints, floats (nan and inf included), bools, strings, lists and tables; a file
written by hand can hold any of them anywhere. These checks refuse what a field cannot
be, with one message naming the field (`what`, e.g. "cal.toml [cam_0] size"), what was
expected, what was found and the fix:

- `number`: a finite int or float (never a bool or a string), optionally an integer, in
  a range;
- `numbers`: nested lists of finite numbers of a given shape -> float64 array;
- `text`: a non-empty string, optionally one of a set;
- `flag`: a bool.
"""

from __future__ import annotations

import math

import numpy as np

from irtrack.records.errors import IrtrackError


def _fail(error, what: str, expected: str, value, fix: str):
    shown = repr(value)
    if len(shown) > 80:
        shown = shown[:77] + "..."
    raise error(f"{what}: expected {expected}, found {shown}" + (f"; {fix}" if fix else ""))


def is_number(value) -> bool:
    """int or float (numpy scalars included), not bool."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_)


def _finite(value) -> bool:
    try:
        return math.isfinite(float(value))
    except OverflowError:  # an int beyond the float range
        return False


def number(value, what: str, *, integer: bool = False, low: float | None = None,
           high: float | None = None, above: float | None = None, below: float | None = None,
           error: type[IrtrackError] = IrtrackError, fix: str = "") -> float | int:
    """A finite number with low <= value <= high, above < value < below (each optional).

    integer: also a whole number (1.0 is accepted as 1); returns an int then.
    """
    expected = "an integer" if integer else "a finite number"
    bounds = []
    if above is not None:
        bounds.append(f"> {above:g}")
    if low is not None:
        bounds.append(f">= {low:g}")
    if high is not None:
        bounds.append(f"<= {high:g}")
    if below is not None:
        bounds.append(f"< {below:g}")
    expected += (" " + " and ".join(bounds)) if bounds else ""
    if not is_number(value) or not _finite(value):
        _fail(error, what, expected, value, fix)
    if integer and float(value) != int(value):
        _fail(error, what, expected, value, fix)
    if (above is not None and not value > above) or (low is not None and value < low) or (
            high is not None and value > high) or (below is not None and not value < below):
        _fail(error, what, expected, value, fix)
    return int(value) if integer else float(value)


def numbers(value, shape: tuple, what: str, *, error: type[IrtrackError] = IrtrackError,
            fix: str = "") -> np.ndarray:
    """Nested lists of finite numbers of exactly `shape` (None = any length) -> float64."""
    want = " x ".join("n" if s is None else str(s) for s in shape)
    expected = f"{want} finite numbers" if len(shape) == 1 else (
        f"a {want} array of finite numbers")

    def walk(v, depth: int) -> bool:
        if depth == len(shape):
            return is_number(v)
        if not isinstance(v, list | tuple | np.ndarray):
            return False
        if shape[depth] is not None and len(v) != shape[depth]:
            return False
        return all(walk(x, depth + 1) for x in v)

    if not walk(value, 0):
        _fail(error, what, expected, value, fix)
    try:
        array = np.array(value, dtype=np.float64)
    except (ValueError, OverflowError):  # ragged rows under a free length; ints beyond floats
        _fail(error, what, expected, value, fix)
    if not np.all(np.isfinite(array)):
        _fail(error, what, expected, value, fix)
    return array


def text(value, what: str, *, choices=None, error: type[IrtrackError] = IrtrackError,
         fix: str = "") -> str:
    """A non-empty string, one of `choices` when given."""
    if choices is not None:
        expected = "one of " + ", ".join(repr(c) for c in choices)
    else:
        expected = "a non-empty string"
    if not isinstance(value, str) or not value or (choices is not None and value not in choices):
        _fail(error, what, expected, value, fix)
    return value


def flag(value, what: str, *, error: type[IrtrackError] = IrtrackError, fix: str = "") -> bool:
    """true or false (TOML booleans; not 0/1, not strings)."""
    if not isinstance(value, bool | np.bool_):
        _fail(error, what, "true or false", value, fix)
    return bool(value)
