"""A campaign on Dask's distributed scheduler: ``run_sweep(campaign, out, ...)``.

Each run not yet in ``out`` (store.ResultStore) is one task, ``task.run_task(campaign, index)``,
named by the campaign's fingerprint and the index, so that the scheduler never holds the same
run twice, and submitted interleaved over the runs' set-ups (``submission_order``); the client
collects the rows as they complete and the store writes them. How it
splits on a cluster: the scheduler hands the tasks to whichever workers are free; the workers
share nothing but the campaign they are sent with each task (no state between tasks beyond
their own identification cache; no files, but for a vision set-up's rig calibration, which a
worker reads from <cache>/calibration/ (irtrack.io.user_cache) when one with the same cache made
it, else makes); the client's Parquet writer is the only sink.
A worker that dies takes its running task with it; the scheduler runs that task again on
another worker (Dask's nanny restarts the dead one) and, the run being pure, its row is the
same. The cluster is a LocalCluster of single-threaded worker processes on 127.0.0.1 (one per
core) unless ``scheduler`` names an existing one (``dask scheduler`` + ``dask worker``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from irtrack.closedloop.sweep.addresses import CONNECT_TIMEOUT_S, probe_scheduler
from irtrack.closedloop.sweep.campaign import Campaign
from irtrack.closedloop.sweep.guards import QuietClose, signals_deferred, written_alone
from irtrack.closedloop.sweep.store import ResultStore
from irtrack.closedloop.sweep.task import run_task
from irtrack.records.errors import ConfigError, one_line
from irtrack.records.file_safety import check_output

DEFAULT_DASHBOARD = "127.0.0.1:8787"
NO_WORKERS_S = 60.0


@dataclass
class SweepSummary:
    """What a sweep did: runs in the campaign, rows found and added, failures, wall time (s),
    where it ran (the dashboard address and worker count)."""

    campaign: str
    out: Path
    n_runs: int
    n_before: int
    n_new: int = 0
    failures: list[tuple[int, str]] = field(default_factory=list)
    wall_s: float = 0.0
    dashboard: str = ""
    workers: int = 0
    interrupted: bool = False
    n_kept: int = 0  # rows in the results file on disk (after the last write)

    @property
    def n_rows(self) -> int:
        """Rows the results file holds (a damaged one's before it is rewritten)."""
        return self.n_kept

    @property
    def runs_per_minute(self) -> float:
        return 60.0 * self.n_new / self.wall_s if self.wall_s > 0 else float("nan")


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int | None = None,
            dashboard: str = DEFAULT_DASHBOARD, connect_timeout_s: float = CONNECT_TIMEOUT_S):
    """A Dask Client: on the scheduler at ``scheduler`` (a Dask scheduler's handshake within
    connect_timeout_s, else ConfigError: addresses.probe_scheduler) or on a new LocalCluster
    of ``workers`` (default: one per core) single-threaded processes bound to 127.0.0.1 (the
    dashboard at ``dashboard``). Closed, with the local cluster, on exit.

    The local cluster's worker processes are forked from a server that ignores SIGINT, so
    that Ctrl-C at the terminal (sent to every process of the foreground group) reaches the
    client alone, which cancels the tasks, writes the rows and closes the cluster; Ctrl-C and
    SIGTERM wait while the cluster starts and closes (guards.signals_deferred), so that neither
    is cut half way."""
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler:
        probe_scheduler(scheduler, connect_timeout_s)
        try:
            client = Client(scheduler, timeout=f"{connect_timeout_s}s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot reach the Dask scheduler {scheduler} ({one_line(exc)});"
                              " start `dask scheduler` and `dask worker` there or drop"
                              " --scheduler") from None
        try:
            yield client
        finally:
            with signals_deferred():
                client.close()
        return
    cluster = client = None
    with dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
        try:
            with signals_deferred():
                _start_forkserver()
                cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                       threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=dashboard, silence_logs=logging.ERROR)
                client = Client(cluster)
                client.register_plugin(QuietClose())
            yield client
        finally:
            with signals_deferred():
                if client is not None:
                    client.close()
                if cluster is not None:
                    cluster.close()


def _start_forkserver() -> None:
    """Start multiprocessing's fork server (with Dask's preloads) ignoring SIGINT, which the
    worker processes forked from it then ignore from their first instruction (Python keeps
    an inherited ignored SIGINT); from the main thread, else as it comes."""
    import multiprocessing.forkserver
    import signal
    import threading

    from distributed.utils import get_mp_context

    get_mp_context()  # sets the server's preloads (distributed and its packages)
    if threading.current_thread() is not threading.main_thread():
        multiprocessing.forkserver.ensure_running()
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        signal.signal(signal.SIGINT, previous)


def run_sweep(
    campaign: Campaign, out: str | Path, scheduler: str | None = None,
    workers: int | None = None, dashboard: str = DEFAULT_DASHBOARD, progress: bool = True,
    client=None, flush_s: float = 1.0, on_row: Callable[[int], None] | None = None,
    log: Callable[[str], None] = print, inputs=(),
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
) -> SweepSummary:
    """Run every run of ``campaign`` that ``out`` lacks; rows are written as they complete.

    This process alone writes ``out`` meanwhile (guards.written_alone: a second sweep on it is
    refused). client: an existing dask.distributed.Client (else ``connect(scheduler, workers,
    dashboard, connect_timeout_s)``). on_row(n_new) is called after each new row (tests use it
    to kill a worker or interrupt). Rows found damaged in ``out`` are logged and run again
    (store.ResultStore). Ctrl-C (KeyboardInterrupt) cancels the remaining tasks, writes the
    rows that completed and re-raises; the summary is on the exception (``exc.summary``).
    """
    path = check_output(out, "--out", inputs)
    with written_alone(path, "--out"):
        store = ResultStore(path, campaign, flush_s, inputs)
        if store.damage:
            log(store.damage)
        summary = SweepSummary(campaign.name, store.path, campaign.n_runs, len(store.done),
                               n_kept=store.n_written)
        todo = [i for i in range(campaign.n_runs) if i not in store.done]
        t0 = time.perf_counter()
        try:
            if todo:
                _connect_and_collect(campaign, todo, store, summary, client, progress, on_row,
                                     log, (scheduler, workers, dashboard, connect_timeout_s))
        except KeyboardInterrupt as exc:
            summary.interrupted = True
            exc.summary = summary
            raise
        finally:
            with signals_deferred():  # the last rows are written whole
                store.flush(force=True)
            summary.n_kept = store.n_written
            summary.wall_s = time.perf_counter() - t0 if todo else 0.0  # 0: no cluster
    return summary


def _connect_and_collect(campaign, todo, store, summary, client, progress, on_row, log,
                         where) -> None:
    ctx = contextlib.nullcontext(client) if client is not None else connect(*where)
    with ctx as client:
        summary.dashboard = client.dashboard_link or ""
        summary.workers = len(client.scheduler_info().get("workers", {}))
        log(f"{campaign.name}: {len(todo)} of {campaign.n_runs} runs to do "
            f"({summary.n_before} already in {store.path}) on {summary.workers} workers;"
            f" dashboard {summary.dashboard or 'none'}")
        _collect(client, campaign, todo, store, summary, progress, on_row)


def _completed(client, pending, no_workers_s: float | None = None):
    """The futures of ``pending`` (dask's as_completed) as they complete; raises ConfigError
    when the cluster has had no worker for no_workers_s (e.g. every worker died importing the
    project), instead of waiting for ever (default NO_WORKERS_S)."""
    no_workers_s = NO_WORKERS_S if no_workers_s is None else no_workers_s
    last_seen = time.monotonic()
    while not pending.is_empty():
        batch = pending.next_batch(block=False)
        if batch:
            yield from batch
            continue
        now = time.monotonic()
        with signals_deferred():  # a Ctrl-C inside Dask's blocking call trips Dask's own cancel
            threads = client.nthreads()
        if threads:
            last_seen = now
        elif now - last_seen > no_workers_s:
            raise ConfigError(
                f"the Dask cluster has had no worker for {no_workers_s:.0f} s; see the "
                "workers' log (a worker that cannot import irtrack dies at its first task) "
                "and run the same command again to resume")
        time.sleep(0.2)


def submission_order(campaign: Campaign, todo: list[int]) -> list[int]:
    """The runs to do, interleaved over their set-ups (set-up seed): the first run of every
    set-up, then the second of every set-up, ... The scheduler hands tasks out in this order, so
    the first workers make different set-ups at once (a vision set-up's calibration from wand
    frames takes tens of seconds and is shared through its file) rather than all the same."""
    position: dict[int, int] = {}  # set-up seed -> its place in the campaign's order
    count: dict[int, int] = {}  # set-up seed -> runs of it ranked so far
    ranked = []
    for i in todo:
        setup = campaign.run(i).setup_seed
        position.setdefault(setup, len(position))
        ranked.append((count.get(setup, 0), position[setup], i))
        count[setup] = count.get(setup, 0) + 1
    return [i for *_, i in sorted(ranked)]


def _collect(client, campaign: Campaign, todo: list[int], store: ResultStore,
             summary: SweepSummary, progress: bool, on_row) -> None:
    from dask.distributed import as_completed

    todo = submission_order(campaign, todo)
    tag = campaign.fingerprint[:12]
    keys = [f"irtrack-run-{tag}-{i}" for i in todo]
    futures = client.map(run_task, [campaign] * len(todo), todo, key=keys, retries=1)
    index_of = {f.key: i for f, i in zip(futures, todo, strict=True)}
    bar = tqdm(total=campaign.n_runs, initial=summary.n_before, desc=campaign.name,
               unit="run", disable=not progress, smoothing=0.05)
    try:
        for future in _completed(client, as_completed(futures)):
            try:
                with signals_deferred():  # a gather cut by Ctrl-C asks the scheduler for a
                    row = future.result()  # key the cancel then forgets: a logged error
            except Exception as exc:  # a run that raised: recorded, the sweep goes on
                summary.failures.append((index_of[future.key], f"{type(exc).__name__}: {exc}"))
                bar.update()
                continue
            if store.add(row):
                summary.n_new += 1
                store.flush()
                if on_row is not None:
                    on_row(summary.n_new)
            bar.update()
    except BaseException:
        with signals_deferred():  # a second Ctrl-C waits till the tasks are cancelled
            client.cancel(futures)
        raise
    finally:
        bar.close()
