"""irtrack-sweep: campaigns of closed-loop runs on Dask, one Parquet row per run.

    irtrack-sweep smoke --out results.parquet                 32 runs on a LocalCluster
    irtrack-sweep robustness --out r.parquet --workers 2
    irtrack-sweep faults --out f.parquet                      the fault campaign over 3 seeds
    irtrack-sweep my.toml --out m.parquet --scheduler tcp://10.0.0.5:8786
    irtrack-sweep --report r.parquet                          tables and PNGs beside it
    irtrack-sweep --list                                      the built-in campaigns

A second call with the same --out resumes: the runs already there are not run again. Ctrl-C
stops the cluster and keeps every row written. Bad input prints one line and exits 2; a run
that raised makes the exit status 1 (the other rows are kept).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from functools import partial
from pathlib import Path

from irtrack.cli.plumbing import (
    OneLineParser,
    fail,
    interrupt_status,
    interrupt_word,
    needs_extra,
    run_command,
)

PROG = "irtrack-sweep"
# the workers of a LocalCluster get single-threaded BLAS from Dask's nanny; the same here, so
# that a run re-done in this process (--report's check) gives the workers' row bit for bit
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description=(
        "Run a campaign of closed-loop runs (controllers x omega x disturbance x seeds x plant "
        "parameters x faults, or x spanwise shapes for the whole wing) as pure tasks on Dask's "
        "distributed scheduler and write one Parquet row per run as runs complete; the same "
        "--out resumes. CAMPAIGN is a built-in name (smoke, paper, robustness, multirate, "
        "faults, measurement_nan, whole_wing; see --list) or a campaign TOML file (layout: "
        "irtrack/closedloop/sweep/campaign.py)."))
    p.add_argument("campaign", nargs="?", metavar="CAMPAIGN", help="built-in name or TOML file")
    p.add_argument("--out", type=Path, metavar="RESULTS.parquet",
                   help="the results file (created, or resumed when it exists)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://127.0.0.1:8786 (default: a "
                   "LocalCluster on this machine)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the LocalCluster (default: one per core)")
    p.add_argument("--dashboard", metavar="HOST:PORT",
                   help="where the LocalCluster serves its dashboard (default 127.0.0.1:8787;"
                   " another free port when taken)")
    p.add_argument("--connect-timeout", type=float, metavar="S",
                   help="with --scheduler: seconds to connect and hear the scheduler's"
                   " handshake before giving up (default 20)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--report", type=Path, metavar="RESULTS.parquet",
                   help="write the summary tables (Markdown, JSON) and PNG plots beside a "
                   "results file and print the tables")
    p.add_argument("--verify", type=int, metavar="N",
                   help="with --report: run N sampled rows again and compare (default 3; 0: "
                   "none)")
    p.add_argument("--list", action="store_true", help="list the built-in campaigns")
    p.add_argument("--cache-dir", type=Path, metavar="DIR",
                   help="where the vision runs' rig calibrations are kept and reused (default:"
                   " $IRTRACK_CACHE, else the user's cache folder, ~/.cache/irtrack); the"
                   " LocalCluster's workers use it too, a remote worker its own IRTRACK_CACHE")
    return p


_fail = partial(fail, PROG, label="")


def main(argv: list[str] | None = None) -> int:
    # a Ctrl-C outside a sweep's own handling (loading, --report): one line
    return run_command(PROG, lambda: _main(argv), "")


def _main(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    from irtrack.records.errors import IrtrackError

    try:
        if args.cache_dir:
            from irtrack.io.user_cache import use_cache_dir
            from irtrack.records.file_safety import check_folder

            use_cache_dir(check_folder(args.cache_dir, "--cache-dir"))
        if args.list:
            return _list()
        if args.report:
            if any(v is not None for v in (args.campaign, args.out, args.scheduler,
                                           args.workers, args.dashboard, args.connect_timeout)):
                return _fail("--report reads a results file: give it alone (with --verify)")
            return _report(args)
        return _sweep(args)
    except IrtrackError as exc:
        return _fail(str(exc))


def _list() -> int:
    from irtrack.closedloop.sweep.campaign import builtin_names, describe, load_campaign

    for name in builtin_names():
        campaign = load_campaign(name)
        print(f"{describe(campaign)}\n    {campaign.doc.get('description', '')}")
    return 0


def _finished(doc: dict, out: Path) -> int | None:
    """The run count when ``out`` already holds every run of this campaign document, each row
    read and its checksum verified (integrity.read_verified), else None. Loads none of the
    closed loop (but the fault campaign's list, for a fault axis): a finished sweep is
    recognised at once (the campaign was validated when the file was written)."""
    from irtrack.closedloop.sweep.campaign import count_runs, fingerprint
    from irtrack.closedloop.sweep.integrity import read_verified

    if not out.is_file():
        return None
    try:
        n = count_runs(doc)
        verified = read_verified(out, n)
        if (verified.fingerprint == fingerprint(doc) and verified.checksummed
                and not verified.damage and set(verified.rows) == set(range(n))):
            return n
    except Exception:  # anything unusual: the full path below says what is wrong
        return None
    return None


def _sweep(args) -> int:
    from irtrack.closedloop.sweep.campaign import load_doc

    if not args.campaign:
        return _fail("give a CAMPAIGN (a built-in name or a TOML file) and --out, or --report"
                     " or --list")
    if not args.out:
        return _fail("give --out RESULTS.parquet (a new file, or one to resume)")
    if (status := needs_extra(PROG, "campaigns", "distributed", "pyarrow")) is not None:
        return status  # Dask's scheduler, the Parquet store
    from irtrack.closedloop.sweep.addresses import (
        CONNECT_TIMEOUT_S,
        check_dashboard,
        check_scheduler,
        check_timeout,
    )

    if args.scheduler is not None and args.dashboard is not None:
        return _fail("--dashboard places the local cluster's dashboard; with --scheduler the "
                     "scheduler serves its own: drop one of them")
    if args.scheduler is not None and args.workers is not None:
        return _fail("--workers sizes the local cluster; with --scheduler the cluster's own "
                     "workers run the tasks: drop one of them")
    if args.connect_timeout is not None and args.scheduler is None:
        return _fail("--connect-timeout bounds the wait for a --scheduler; the local cluster"
                     " starts on this machine: drop it or give --scheduler")
    if args.workers is not None and not 1 <= args.workers <= 512:
        return _fail(f"--workers {args.workers}: expected 1 to 512")
    if args.verify is not None:
        return _fail("--verify applies to --report; drop it")
    scheduler = check_scheduler(args.scheduler) if args.scheduler is not None else None
    dashboard = check_dashboard(args.dashboard) if args.dashboard is not None else None
    timeout_s = (check_timeout(args.connect_timeout) if args.connect_timeout is not None
                 else CONNECT_TIMEOUT_S)
    done = _finished(load_doc(args.campaign)[0], args.out)
    if done is not None:
        print(f"{done} of {done} runs already in {args.out} (every row verified): nothing to"
              " do")
        return 0
    from irtrack.closedloop.sweep.campaign import describe, load_campaign
    from irtrack.closedloop.sweep.execute import DEFAULT_DASHBOARD, run_sweep
    from irtrack.records.file_safety import check_output

    campaign = load_campaign(args.campaign)
    inputs = [args.campaign] if Path(args.campaign).is_file() else []
    check_output(args.out, "--out", inputs)
    print(describe(campaign))
    try:
        summary = run_sweep(campaign, args.out, scheduler, args.workers,
                            dashboard or DEFAULT_DASHBOARD, progress=not args.no_progress,
                            inputs=inputs, connect_timeout_s=timeout_s, log=_log)
    except KeyboardInterrupt as exc:
        for sig in (signal.SIGINT, signal.SIGTERM):  # already stopping: a second one waits
            signal.signal(sig, signal.SIG_IGN)
        s = getattr(exc, "summary", None)
        rows = f"{s.n_rows} rows" if s else "the rows written before"
        print(f"{PROG}: {interrupt_word(exc)}; {rows} kept in {args.out}; run the same command"
              " again to resume", file=sys.stderr)
        return interrupt_status(exc)
    if summary.n_new == 0 and not summary.failures:
        print(f"{summary.n_rows} of {summary.n_runs} runs already in {args.out}: nothing to do")
        return 0
    print(f"{summary.n_rows} of {summary.n_runs} rows in {args.out} ({summary.n_new} new in "
          f"{summary.wall_s:.1f} s: {summary.runs_per_minute:.0f} runs/min on "
          f"{summary.workers} workers)")
    if summary.failures:
        index, error = summary.failures[0]
        return _fail(f"{len(summary.failures)} runs raised and have no row (first: run {index}:"
                     f" {error}); fix the cause and run the same command again", 1)
    return 0


def _log(message: str) -> None:
    print(message, flush=True)


def _report(args) -> int:
    if (status := needs_extra(PROG, "campaigns", "pyarrow")) is not None:
        return status  # the Parquet store
    from irtrack.closedloop.sweep.report import write_report

    verify = 3 if args.verify is None else args.verify
    if not 0 <= verify <= 100:
        return _fail(f"--verify {verify}: expected 0 to 100")
    paths, text, verified = write_report(args.report, verify=verify)
    print(text)
    if verified is not None:
        print(verified["message"])
    print("wrote:", ", ".join(str(p) for p in paths))
    if verified is not None and not verified["ok"]:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
