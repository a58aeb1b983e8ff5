"""How every console script talks to its user when something goes wrong, in one place.

- `OneLineParser`: argparse whose usage errors are one line,
  `<prog>: error: <message> (see <prog> --help)`, exit status 2;
- `fail(prog, message)`: the one line of a refused input, `<prog>: error: <message>`, -> 2;
- `run_command(prog, body, stopped)`: `body()` with warnings as one line each
  (`<prog>: warning: <message>`) and SIGTERM raised like Ctrl-C; a stop prints
  `<prog>: interrupted<stopped>` (or `terminated (SIGTERM)`) and gives 130 (143 for SIGTERM);
- `loading(prog)`, around a command's imports: Ctrl-C or SIGTERM meanwhile is one line too;
  `sigterm_as_interrupt`, `Terminated`, `interrupt_status`, `interrupt_word`: the signal
  handling itself, kept in irtrack.io.files (the sweep's guards use it below the CLIs) and
  taken from here by the console scripts;
- `needs_extra(prog, extra, *modules)`: the one line naming the extra to install when an
  optional dependency is missing (exit 2).

Exit statuses: 0 done, 2 bad input or a missing extra (nothing lost), 130 / 143 stopped by
Ctrl-C / SIGTERM (irtrack-sweep: 1 when runs raised, their rows left out).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import sys
import warnings
from collections.abc import Callable, Iterator

from irtrack.io.files import (
    Terminated,
    interrupt_status,
    interrupt_word,
    loading,
    sigterm_as_interrupt,
)
from irtrack.records.errors import one_line

__all__ = ["OneLineParser", "fail", "one_line_warnings", "run_command", "needs_extra",
           "Terminated", "interrupt_status", "interrupt_word", "loading", "sigterm_as_interrupt"]


class OneLineParser(argparse.ArgumentParser):
    """argparse with a one-line usage error instead of the usage block, exit status 2;
    `command` names the command in it (default: prog; a subcommand's parser passes its
    command's name)."""

    def __init__(self, *args, command: str | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.command = command or self.prog

    def error(self, message: str):
        self.exit(2, f"{self.command}: error: {message} (see {self.command} --help)\n")


def fail(prog: str, message: str, status: int = 2, *, label: str = "error: ") -> int:
    """Print `<prog>: <label><message>` on stderr as one line (a library's lines joined:
    records.errors.one_line); returns `status` (the command's exit)."""
    print(f"{prog}: {label}{one_line(message)}", file=sys.stderr)
    return status


@contextlib.contextmanager
def one_line_warnings(prog: str) -> Iterator[None]:
    """Within the block a warning prints as `<prog>: warning: <message>` (no source line)."""
    previous = warnings.formatwarning

    def one_line(message, category, filename, lineno, line=None) -> str:
        return f"{prog}: warning: {message}\n"

    warnings.formatwarning = one_line
    try:
        yield
    finally:
        warnings.formatwarning = previous


def run_command(prog: str, body: Callable[[], int], stopped: str = "; nothing was written"
                ) -> int:
    """`body()` -> its exit status, with one-line warnings and SIGTERM as an interrupt; a
    Ctrl-C or SIGTERM not handled inside prints `<prog>: interrupted<stopped>` -> 130 / 143."""
    with one_line_warnings(prog):
        try:
            with sigterm_as_interrupt():
                return body()
        except KeyboardInterrupt as exc:
            print(f"{prog}: {interrupt_word(exc)}{stopped}", file=sys.stderr)
            return interrupt_status(exc)


def needs_extra(prog: str, extra: str, *modules: str) -> int | None:
    """None when every one of `modules` (top-level names) can be imported; else prints the
    one line naming the extra that installs them (`pip install 'irtrack[<extra>]'`) -> 2."""
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if not missing:
        return None
    return fail(prog, f"this needs {', '.join(missing)}, not installed; install the extra:"
                f" pip install 'irtrack[{extra}]'")
