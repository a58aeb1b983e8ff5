"""Reading inputs with one error and writing one output atomically (the file I/O of the
records: Rig.load/save, MarkerLayout.load/save; every output of irtrack goes through it).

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
"""

from __future__ import annotations

import atexit
import errno
import os
import shutil
import stat
import tempfile
import tomllib
from collections.abc import Callable, Iterable
from pathlib import Path

from irtrack.records.errors import IrtrackError, OutputError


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
