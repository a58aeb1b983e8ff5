"""Exceptions of irtrack: each names the offending value and the fix.

All derive from `IrtrackError` and from `ValueError`, so callers that catch
ValueError for bad input keep working.
"""


class IrtrackError(ValueError):
    """Base class of every irtrack input error."""


def one_line(message: object) -> str:
    """An error's text as the one line a command prints: a library's message that runs over
    several lines (pyarrow's, OpenCV's) joined, blanks collapsed."""
    return " ".join(str(message).split())


class CalibrationError(IrtrackError):
    """A calibration (file or solve) is unusable: what is wrong and what to do."""


class SceneError(IrtrackError):
    """A scene / marker-layout description is invalid."""


class FrameError(IrtrackError):
    """An image or frame set cannot be processed (dtype, shape, unreadable file)."""


class ConfigError(IrtrackError):
    """A scenario, plant or rig TOML has an unknown key or an invalid value."""


class ShapeError(IrtrackError):
    """An array argument has the wrong shape: message says expected and found."""


def check_shape(name: str, array, expected: tuple) -> None:
    """Raise ShapeError unless `array.shape` matches `expected` (None = any size).

    >>> check_shape("points_world_mm", np.zeros((4, 3)), (None, 3))
    """
    shape = getattr(array, "shape", None)
    if shape is None or len(shape) != len(expected) or any(
        e is not None and e != s for e, s in zip(expected, shape, strict=True)
    ):
        want = "(" + ", ".join("n" if e is None else str(e) for e in expected) + ")"
        raise ShapeError(f"{name}: expected shape {want} but found {shape}")


class OutputError(IrtrackError):
    """An output path cannot be written safely (not a regular file, an input, no folder)."""
