"""Where irtrack keeps what it makes for a user, whatever the working directory.

    <cache>/calibration/   the closed loop's own rig calibrations (made once, then reused)
    <cache>/runs/          the recordings of `irtrack-run` (runs/<time>.rrd)

<cache> is $IRTRACK_CACHE when it is set, else the user's cache directory as platformdirs
names it ($XDG_CACHE_HOME/irtrack or ~/.cache/irtrack on Linux, ~/Library/Caches/irtrack on
macOS). `irtrack-run --cache-dir DIR` and `irtrack-sweep --cache-dir DIR` set IRTRACK_CACHE
for their process and the worker processes it starts (`use_cache_dir`), so that a sweep
started in any folder finds the calibrations that earlier runs made.
"""

from __future__ import annotations

import os
from pathlib import Path

from platformdirs import user_cache_path

ENV = "IRTRACK_CACHE"


def cache_dir() -> Path:
    """$IRTRACK_CACHE (made absolute), else the user's cache directory for irtrack."""
    chosen = os.environ.get(ENV, "").strip()
    return Path(chosen).expanduser().absolute() if chosen else user_cache_path("irtrack")


def calibration_dir() -> Path:
    return cache_dir() / "calibration"


def recordings_dir() -> Path:
    return cache_dir() / "runs"


def use_cache_dir(folder: str | os.PathLike) -> Path:
    """Make `folder` the cache of this process and of the processes it starts (IRTRACK_CACHE);
    returns it absolute."""
    os.environ[ENV] = str(Path(folder).expanduser().absolute())
    return cache_dir()
