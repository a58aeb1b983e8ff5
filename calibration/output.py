"""Writing calibration outputs safely: atomic replace, the old file kept as a backup.

`check_writable` runs before the (long) solve so a bad `-o` fails at once;
`write_rig` / `write_json` write a temp file in the target's folder, move an
existing target to `<name>.bak` (or `<name>.N.bak` when that exists), then
rename the temp file into place. If anything fails the old file is untouched.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

from irtrack.errors import CalibrationError
from irtrack.rig import Rig


def check_writable(path: str | os.PathLike, what: str = "output") -> Path:
    """Raise CalibrationError unless `path` can be written (folder exists and is writable)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise CalibrationError(f"{what} {path} is a folder; give a file name, e.g. {path}/out")
    if not folder.is_dir():
        raise CalibrationError(f"cannot write {what} {path}: folder {folder} does not exist;"
                               " create it or choose another path")
    probe = folder / f".{path.name}.probe{os.getpid()}"
    try:
        with open(probe, "wb"):
            pass
    except OSError as exc:
        raise CalibrationError(f"cannot write {what} {path}: {exc.strerror}; choose another"
                               " path") from exc
    finally:
        probe.unlink(missing_ok=True)
    return path


def backup_path(path: Path) -> Path:
    """First free of <name>.bak, <name>.2.bak, <name>.3.bak, ..."""
    candidate = path.with_name(path.name + ".bak")
    n = 2
    while candidate.exists():
        candidate = path.with_name(f"{path.name}.{n}.bak")
        n += 1
    return candidate


def _replace_with_backup(tmp: Path, path: Path) -> Path | None:
    backup = None
    if path.exists():
        backup = backup_path(path)
        try:
            os.link(path, backup)  # the old file itself, under its backup name
        except OSError:
            shutil.copy2(path, backup)
    os.replace(tmp, path)
    return backup


def _write(path: str | os.PathLike, write) -> Path | None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        return _replace_with_backup(tmp, path)
    except OSError as exc:
        raise CalibrationError(f"cannot write {path}: {exc.strerror}; the old file (if any)"
                               " is untouched") from exc
    finally:
        tmp.unlink(missing_ok=True)


def write_rig(path: str | os.PathLike, rig: Rig) -> Path | None:
    """Write the calibration TOML atomically; returns the backup path of an old file."""
    return _write(path, rig.save)


def write_json(path: str | os.PathLike, data: dict) -> Path | None:
    """Write JSON atomically (sorted keys, so the same input gives the same file)."""
    def dump(tmp: Path) -> None:
        with open(tmp, "w") as f:
            json.dump(_finite(data), f, indent=2, sort_keys=True, allow_nan=False,
                      default=_json_default)
            f.write("\n")
    return _write(path, dump)


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def _finite(value):
    """NaN / inf -> None (JSON has no NaN), recursively."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
