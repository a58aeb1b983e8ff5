"""A campaign on Dask's distributed scheduler: ``run_sweep(campaign, out, ...)``.

Each run not yet in ``out`` (store.ResultStore) is one task, ``task.run_task(campaign, index)``,
named by the campaign's fingerprint and the index, so that the scheduler never holds the same
run twice, and submitted interleaved over the runs' set-ups (``submission_order``); the client
collects the rows as they complete and the store writes them. How it
splits on a cluster: the scheduler hands the tasks to whichever workers are free; the workers
share nothing but the campaign they are sent with each task (no state between tasks beyond
their own identification cache; no files, but for a vision set-up's rig calibration, which a
worker reads from <cache>/calibration/ (irtrack.user_cache) when one with the same cache made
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

from distributed import WorkerPlugin
from tqdm import tqdm

from irtrack.closedloop.sweep.campaign import Campaign
from irtrack.closedloop.sweep.store import ResultStore
from irtrack.closedloop.sweep.task import run_task
from irtrack.errors import ConfigError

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

    @property
    def n_rows(self) -> int:
        return self.n_before + self.n_new

    @property
    def runs_per_minute(self) -> float:
        return 60.0 * self.n_new / self.wall_s if self.wall_s > 0 else float("nan")


class IgnoreInterrupt(WorkerPlugin):
    """Worker plugin of the local cluster: its worker processes ignore SIGINT, so that Ctrl-C
    in the terminal (sent to every process of the foreground group) reaches the client alone,
    which cancels the tasks, writes the rows and closes the cluster."""

    def setup(self, worker) -> None:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int | None = None,
            dashboard: str = DEFAULT_DASHBOARD):
    """A Dask Client: on the scheduler at ``scheduler`` or on a new LocalCluster of
    ``workers`` (default: one per core) single-threaded processes bound to 127.0.0.1 (the
    dashboard at ``dashboard``). Closed, with the local cluster, on exit."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot reach the Dask scheduler {scheduler} ({exc}); start "
                              "`dask scheduler` and `dask worker` there or drop --scheduler"
                              ) from None
        try:
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                           processes=True, host="127.0.0.1", dashboard_address=dashboard,
                           silence_logs=logging.ERROR)
    try:
        client = Client(cluster)
        try:
            client.register_plugin(IgnoreInterrupt(), name="irtrack-ignore-interrupt")

            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def run_sweep(
    campaign: Campaign, out: str | Path, scheduler: str | None = None,
    workers: int | None = None, dashboard: str = DEFAULT_DASHBOARD, progress: bool = True,
    client=None, flush_s: float = 1.0, on_row: Callable[[int], None] | None = None,
    log: Callable[[str], None] = print, inputs=(),
) -> SweepSummary:
    """Run every run of ``campaign`` that ``out`` lacks; rows are written as they complete.

    client: an existing dask.distributed.Client (else ``connect(scheduler, workers,
    dashboard)``). on_row(n_new) is called after each new row (tests use it to kill a worker or
    interrupt). Ctrl-C (KeyboardInterrupt) cancels the remaining tasks, writes the rows that
    completed and re-raises; the summary is on the exception (``exc.summary``).
    """
    store = ResultStore(out, campaign, flush_s, inputs)
    summary = SweepSummary(campaign.name, store.path, campaign.n_runs, len(store.done))
    todo = [i for i in range(campaign.n_runs) if i not in store.done]
    if not todo:
        return summary
    t0 = time.perf_counter()
    ctx = contextlib.nullcontext(client) if client is not None else connect(
        scheduler, workers, dashboard)
    try:
        with ctx as client:
            summary.dashboard = client.dashboard_link or ""
            summary.workers = len(client.scheduler_info().get("workers", {}))
            log(f"{campaign.name}: {len(todo)} of {campaign.n_runs} runs to do "
                f"({summary.n_before} already in {store.path}) on {summary.workers} workers;"
                f" dashboard {summary.dashboard or 'none'}")
            _collect(client, campaign, todo, store, summary, progress, on_row)
    except KeyboardInterrupt as exc:
        summary.interrupted = True
        exc.summary = summary
        raise
    finally:
        store.flush(force=True)
        summary.wall_s = time.perf_counter() - t0
    return summary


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
        if client.nthreads():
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
                row = future.result()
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
        client.cancel(futures)
        raise
    finally:
        bar.close()
