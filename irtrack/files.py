"""Reading TOML inputs and writing outputs without losing data.

`load_toml` opens a TOML file and maps every way it can fail (missing, a folder,
unreadable, not UTF-8, not TOML) to one exception naming the file and the fix.

`atomic_write` is the one way outputs are written: the rules are
- never replace anything that is not a regular file (a symlink, a device node,
  a folder, a FIFO): refuse it;
- refuse an output that is one of the run's inputs;
- write a temporary file beside the target, then rename it into place, so the
  target is either the old file or the whole new one;
- keep an existing target as `<name>.bak` (`<name>.2.bak`, ... when taken);
- remove the temporary file on any failure, including Ctrl-C; a temporary still there
  when the process exits (an uncaught exception, SIGTERM) is removed at exit; a folder
  made for an output that was not written is removed again when it is empty.

`read_text` reads a text input (a CSV) with the same one-error mapping as `load_toml`,
refusing binary and non-UTF-8 files.

`sigterm_as_interrupt` makes SIGTERM raise `Terminated` (a KeyboardInterrupt), so that a
command cleans up as on Ctrl-C; `interrupt_status` gives the exit status (130, or 143 for
SIGTERM); `loading`, around a command's imports, exits with one line on either. A process
forked meanwhile (a worker of a multiprocessing pool) leaves Ctrl-C to the command and ends
quietly on SIGTERM, so that a stopped command prints one line, not a traceback per worker.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import json
import math
import os
import shutil
import signal
import stat
import sys
import tempfile
import threading
import tomllib
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from irtrack.errors import IrtrackError, OutputError


def load_toml(path: str | os.PathLike, what: str, error: type[IrtrackError] = IrtrackError,
              fix: str = "pass an existing TOML file") -> dict:
    """Read a TOML file -> dict; every failure raises `error` naming `what`, the path and a fix.

    what: e.g. "scenario file"; fix: what to do when the file is missing.
    """
    path = Path(path)
    try:
        _regular_input(path, what, error, MAX_TOML_BYTES)
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError as exc:
        raise error(f"{what} {path} does not exist; {fix}") from exc
    except IsADirectoryError as exc:
        raise error(f"{what} {path} is a folder; pass the TOML file inside it") from exc
    except PermissionError as exc:
        raise error(f"{what} {path} cannot be read (permission denied); fix its"
                    " permissions") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{what} {path} is not valid TOML ({exc}); restore it from its backup"
                    " (*.bak) or write it again") from exc
    except OSError as exc:
        raise error(f"{what} {path} cannot be read: {exc.strerror or exc}") from exc


def read_text(path: str | os.PathLike, what: str, error: type[IrtrackError] = IrtrackError,
              fix: str = "pass an existing file") -> str:
    """The whole of a UTF-8 text file (a CSV) -> str; every failure (missing, a folder,
    unreadable, binary, not UTF-8) raises `error` naming `what` and the path."""
    path = Path(path)
    try:
        _regular_input(path, what, error)
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise error(f"{what} {path} does not exist; {fix}") from exc
    except IsADirectoryError as exc:
        raise error(f"{what} {path} is a folder; pass the file inside it") from exc
    except PermissionError as exc:
        raise error(f"{what} {path} cannot be read (permission denied); fix its"
                    " permissions") from exc
    except OSError as exc:
        raise error(f"{what} {path} cannot be read: {exc.strerror or exc}") from exc
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise error(f"{what} {path} is UTF-16 text; save it as UTF-8 (plain CSV)")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise error(f"{what} {path} is a binary file, not text (a NUL byte at offset {nul});"
                    " pass the CSV file itself")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path} is not UTF-8 text (byte {exc.start} is"
                    f" 0x{data[exc.start]:02x}); save it as UTF-8 or pass the CSV itself"
                    ) from exc


MAX_TOML_BYTES = 64 << 20  # a settings or calibration file is kilobytes; more is not one


def _regular_input(path: Path, what: str, error: type[IrtrackError],
                   max_bytes: int | None = None) -> None:
    """Raise `error` unless `path` (links followed) is a regular file of at most `max_bytes`:
    a device (/dev/zero), a FIFO or a socket would block or never end. OSError (missing, a
    folder, no permission) is left to the caller's mapping."""
    st = os.stat(path)
    if stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what} {path} is not a regular file (a device, a FIFO or a socket); pass"
                    " the file itself")
    if max_bytes is not None and st.st_size > max_bytes:
        raise error(f"{what} {path} is {st.st_size / 2**20:.0f} MiB, not a settings file (at"
                    f" most {max_bytes >> 20} MiB); pass the right file")


def backup_path(path: Path) -> Path:
    """First free of <name>.bak, <name>.2.bak, <name>.3.bak, ..."""
    candidate = path.with_name(path.name + ".bak")
    n = 2
    while candidate.exists() or candidate.is_symlink():
        candidate = path.with_name(f"{path.name}.{n}.bak")
        n += 1
    return candidate


def check_output(path: str | os.PathLike, what: str = "output",
                 inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """Raise OutputError unless `path` can be written safely; returns it as a Path.

    Run before long work so that a bad output path fails at once.
    """
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(f"cannot write {what} {path}: {exc.strerror}; choose another"
                          " path") from exc
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise OutputError(f"{what} {path} is a folder; give a file name, e.g. {path}/out")
    if st is not None and not stat.S_ISREG(st.st_mode):
        kind = "a symbolic link" if stat.S_ISLNK(st.st_mode) else "not a regular file"
        raise OutputError(f"{what} {path} is {kind}; irtrack only replaces regular files:"
                          " choose another path")
    for other in inputs:
        if other is not None and _same_file(path, Path(other)):
            raise OutputError(f"{what} {path} is also an input of this run; choose another"
                              " path so that the input is not overwritten")
    _check_writable(path.absolute().parent, path, what)
    return path


def check_folder(path: str | os.PathLike, what: str = "output folder") -> Path:
    """Raise OutputError unless `path` is (or can be made) a writable folder."""
    path = Path(path)
    if (path.exists() or path.is_symlink()) and not path.is_dir():
        raise OutputError(f"{what} {path} is not a folder; give the path of a folder (new or"
                          " existing)")
    _check_writable(path.absolute(), path, what)
    return path


def _check_writable(folder: Path, path: Path, what: str) -> None:
    """Raise OutputError unless the nearest existing one of `folder` and its parents (the
    missing ones are created) is a folder this process can create files in."""
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise OutputError(f"cannot write {what} {path}: {folder} is not a folder; choose"
                          " another path")
    if not os.access(folder, os.W_OK | os.X_OK) or not _can_create_in(folder):
        raise OutputError(f"cannot write {what} {path}: folder {folder} is not writable;"
                          " choose another path")


def _can_create_in(folder: Path) -> bool:
    """Whether a file can be created in `folder` (tried: modes alone do not tell for root,
    an immutable folder or a read-only mount)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".irtrack-probe-", dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(name)
    return True


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def atomic_write(path: str | os.PathLike, write: Callable[[Path], object],
                 what: str = "output", inputs: Iterable[str | os.PathLike] = (),
                 backup: bool = True) -> Path | None:
    """Write `path` through `write(tmp_path)`, atomically; returns the backup of an old file.

    write: called with a temporary path in the target's folder; it creates that file.
    backup: keep an existing target as `<name>.bak` (else it is replaced whole).
    Raises OutputError (the old file untouched, no temporary left) on any failure.
    """
    path = check_output(path, what, inputs)
    tmp = temporary_path(path)
    made: list[Path] = []
    done = False
    try:
        made = make_folders(path.parent)
        write(tmp)
        old = commit(tmp, path, what, backup)
        done = True
        return old
    except OSError as exc:
        raise OutputError(f"cannot write {what} {path}: {exc.strerror or exc}; the old file"
                          " (if any) is untouched") from exc
    finally:
        discard(tmp)
        if not done:
            remove_empty(made)


def make_folders(folder: Path) -> list[Path]:
    """Create `folder` and its missing parents; returns those made, outermost first."""
    made, f = [], Path(folder).absolute()
    while not (f.exists() or f.is_symlink()) and f != f.parent:
        made.append(f)
        f = f.parent
    Path(folder).mkdir(parents=True, exist_ok=True)
    return made[::-1]


def remove_empty(folders: list[Path]) -> None:
    """Remove the folders `make_folders` made, innermost first, while they are empty."""
    for folder in reversed(folders):
        try:
            folder.rmdir()
        except OSError:  # not empty (or gone): keep it and its parents
            return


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


_LIVE: dict[Path, int] = {}  # temporary files not yet committed or discarded -> their pid


def temporary_path(path: Path) -> Path:
    """Where an output is written before `commit` renames it into place: beside it, hidden.
    Until committed or discarded it is removed when the process exits."""
    tmp = Path(path).absolute().with_name(f".{Path(path).name}.tmp{os.getpid()}")
    _LIVE[tmp] = os.getpid()
    return tmp


@atexit.register
def _discard_left_over() -> None:
    """Remove this process's temporaries that nothing committed (a forked worker leaves
    its parent's alone)."""
    for tmp, pid in list(_LIVE.items()):
        if pid == os.getpid():
            discard(tmp)


def commit(tmp: Path, path: Path, what: str = "output", backup: bool = True) -> Path | None:
    """Rename the finished temporary file `tmp` onto `path` (checked again: a regular file or
    nothing), keeping an existing `path` as its backup; returns the backup or None."""
    check_output(path, what)
    old = None
    if backup and path.exists():
        old = backup_path(path)
        try:
            os.link(path, old)  # the old file itself, under its backup name
        except OSError:
            shutil.copy2(path, old)
    os.replace(tmp, path)
    _LIVE.pop(Path(tmp).absolute(), None)
    return old


def discard(tmp: Path) -> None:
    """Remove a temporary file if it is there."""
    _LIVE.pop(Path(tmp).absolute(), None)
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass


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
