"""What a sweep holds for its life: its results file alone (``written_alone``: the lock of
irtrack.io.files.made_once, not waited for), and Ctrl-C / SIGTERM deferred while its cluster
starts or closes (``signals_deferred``), so that neither is cut half way; and a local
cluster's workers that close without noise (``QuietClose``)."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

from distributed.diagnostics.plugin import WorkerPlugin

from irtrack.io.files import Terminated, lock_beside
from irtrack.records.errors import OutputError


@contextlib.contextmanager
def written_alone(path: Path, what: str = "output") -> Iterator[None]:
    """Within the block this process alone writes `path`: OutputError, one line, when another
    process holds its lock."""
    with lock_beside(path, wait=False) as mine:
        if not mine:
            raise OutputError(f"{what} {path} is being written by another process (its lock"
                              f" {path.with_name(f'.{path.name}.lock')} is held); wait for it"
                              " to finish or give another path")
        yield


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Within the block Ctrl-C and SIGTERM wait: either is raised (KeyboardInterrupt,
    Terminated) when the block ends, so that what it does (start or close a pool of
    processes) is never cut half way. Elsewhere than the main thread it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: got.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> BaseException | None:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if not got:
            return None
        return Terminated(f"signal {got[0]}") if signal.SIGTERM in got else KeyboardInterrupt()

    try:
        yield
    except BaseException:
        stop = restore()
        if stop is not None:  # the signal comes first: it is what the user asked for
            raise stop from None
        raise
    stop = restore()
    if stop is not None:
        raise stop


class QuietClose(WorkerPlugin):
    """A worker plugin that drops the worker's "Failed to communicate with scheduler during
    heartbeat" error once the worker is no longer running: a heartbeat still in flight when
    the cluster closes (Dask logs it with a traceback; a busy worker's heartbeats are slow, so
    a loaded host shows it often) is the close itself, not a fault. While the worker runs, the
    error is logged as before."""

    name = "irtrack-quiet-close"

    def setup(self, worker) -> None:
        import logging

        from distributed.core import Status

        def keep(record: logging.LogRecord) -> bool:
            return (worker.status in (Status.running, Status.paused)
                    or "during heartbeat" not in record.getMessage())

        logging.getLogger("distributed.worker").addFilter(keep)
