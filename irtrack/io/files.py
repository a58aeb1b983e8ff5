"""Writing a run's outputs together, JSON summaries, and stopping a command cleanly.

`Outputs` stages every output of one run and commits them all or none (each by the rules of
irtrack.records.file_safety.atomic_write); `made_once` lets one process at a time make a
file; `write_json` writes a summary with NaN as null.

`sigterm_as_interrupt` makes SIGTERM raise `Terminated` (a KeyboardInterrupt), so that a
command cleans up as on Ctrl-C; `interrupt_status` gives the exit status (130, or 143 for
SIGTERM); `loading`, around a command's imports, exits with one line on either. A process
forked meanwhile (a worker of a multiprocessing pool) leaves Ctrl-C to the command and ends
quietly on SIGTERM, so that a stopped command prints one line, not a traceback per worker.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from irtrack.records.errors import OutputError
from irtrack.records.file_safety import (
    atomic_write,
    check_output,
    commit,
    discard,
    make_folders,
    remove_empty,
    temporary_path,
)


class Outputs:
    """The outputs of one run, all or nothing: `write` stages each in a temporary file;
    leaving the `with` block normally commits them all (existing files kept as backups), an
    exception (Ctrl-C included) removes every staged file and replaces nothing.

        with Outputs(inputs=[calibration]) as out:
            out.write(path_a, writer_a, "markers CSV")
            out.write(path_b, writer_b, "wing CSV")
    """

    def __init__(self, inputs: Iterable[str | os.PathLike] = ()):
        self.inputs = [i for i in inputs if i is not None]
        self.staged: list[tuple[Path, Path, str]] = []
        self.backups: dict[Path, Path] = {}
        self.made: list[Path] = []  # folders made for the staged files

    def write(self, path: str | os.PathLike, write: Callable[[Path], object],
              what: str = "output") -> None:
        path = check_output(path, what, self.inputs)
        if any(path.resolve() == p.resolve() for _, p, _ in self.staged):
            raise OutputError(f"{what} {path} is written twice by this run; give each output"
                              " its own path")
        tmp = temporary_path(path)
        self.staged.append((tmp, path, what))
        try:
            self.made += make_folders(path.parent)
            write(tmp)
        except OSError as exc:
            raise OutputError(f"cannot write {what} {path}: {exc.strerror or exc}; nothing of"
                              " this run was written") from exc

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        committed = False
        try:
            if exc_type is None:
                for _, path, what in self.staged:  # every target still writable, or none
                    check_output(path, what, self.inputs)
                for tmp, path, what in self.staged:
                    old = commit(tmp, path, what)
                    committed = True
                    if old is not None:
                        self.backups[path] = old
        except OSError as err:
            raise OutputError(f"cannot write {path}: {err.strerror or err}") from err
        finally:
            for tmp, _, _ in self.staged:
                discard(tmp)
            if not committed:  # innermost first; a folder that holds anything stays
                for folder in reversed(self.made):
                    remove_empty([folder])
        return False


@contextlib.contextmanager
def made_once(path: Path) -> Iterator[None]:
    """Within the block this process is the only one making `path`: an exclusive lock on
    the hidden file .<name>.lock beside it (fcntl.flock; released when the block ends or the
    process dies), so that two processes that would make the same file take turns and the
    second can find it made. Where there is no flock, or the lock file cannot be made (the
    write of `path` then says why), nothing is locked."""
    with lock_beside(path, wait=True):
        yield


@contextlib.contextmanager
def lock_beside(path: Path, wait: bool) -> Iterator[bool]:
    """made_once's lock for the block (wait: till another process releases it); yields False
    when another holds it and not `wait`, else True (locked, or nothing to lock with)."""
    try:
        import fcntl

        path.parent.mkdir(parents=True, exist_ok=True)
        f = open(path.with_name(f".{path.name}.lock"), "a")
    except (ImportError, OSError):
        yield True
        return
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt so that the same clean-up runs."""


_HANDLING = [0]  # sigterm_as_interrupt blocks active in this process


def _quiet_child() -> None:
    """In a child forked inside sigterm_as_interrupt (a pool's worker): Ctrl-C, which the
    terminal sends to the whole process group, is the parent's to handle (it stops the
    pool), and SIGTERM (the pool's terminate) ends the child at once, without a traceback."""
    if _HANDLING[0]:
        _HANDLING[0] = 0
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


os.register_at_fork(after_in_child=_quiet_child)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block SIGTERM raises Terminated in the main thread (the previous handler
    is restored after); elsewhere than the main thread it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum, frame):
        raise Terminated(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, terminate)
    _HANDLING[0] += 1
    try:
        yield
    finally:
        _HANDLING[0] -= 1
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def loading(prog: str) -> Iterator[None]:
    """Around the module-level imports of the command `prog` (seconds of numpy, scipy, numba,
    OpenCV, before its main() runs): Ctrl-C or SIGTERM meanwhile prints one line and exits at
    once with the status of the signal (nothing is written yet), rather than a traceback
    through the imports, or an interrupt that some library's import swallows.

    Only in the command's own process (sys.argv[0] named `prog`, the main thread): a module
    imported as a library keeps its caller's handlers; an ignored Ctrl-C stays ignored.
    """
    argv0 = (getattr(sys, "argv", None) or [""])[0]
    if Path(argv0).name != prog or threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        exc = Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()
        os.write(2, f"{prog}: {interrupt_word(exc)}; nothing was written\n".encode())
        os._exit(interrupt_status(exc))

    signals = [signal.SIGTERM] + ([signal.SIGINT] if signal.getsignal(signal.SIGINT)
                                  is not signal.SIG_IGN else [])
    previous = {s: signal.signal(s, stop) for s in signals}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def interrupt_status(exc: BaseException) -> int:
    """Exit status of a command stopped by `exc`: 143 for SIGTERM, 130 for Ctrl-C."""
    return 128 + signal.SIGTERM if isinstance(exc, Terminated) else 128 + signal.SIGINT


def interrupt_word(exc: BaseException) -> str:
    """'terminated (SIGTERM)' or 'interrupted' for the one line a stopped command prints."""
    return "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"


def json_writer(doc: dict) -> Callable[[Path], None]:
    """A writer (for atomic_write / Outputs.write) of `doc` as indented JSON; NaN and inf
    become null, numpy scalars and arrays numbers and lists."""
    def dump(tmp: Path) -> None:
        with open(tmp, "w") as f:
            json.dump(_finite(doc), f, indent=2, allow_nan=False, default=_json_default)
            f.write("\n")
    return dump


def write_json(path: str | os.PathLike, doc: dict, what: str = "JSON summary",
               inputs: Iterable[str | os.PathLike] = ()) -> Path | None:
    """Write `doc` as JSON (json_writer) through `atomic_write`; returns the backup or None."""
    return atomic_write(path, json_writer(doc), what, inputs)


def _json_default(value):
    if hasattr(value, "tolist"):  # numpy scalars and arrays
        return _finite(value.tolist())
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def _finite(value):
    """NaN / inf -> None (JSON has no NaN), recursively through dicts, lists, tuples."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "dtype") and value.shape == () and value.dtype.kind == "f":
        return None if not math.isfinite(float(value)) else float(value)
    return value
