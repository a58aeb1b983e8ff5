"""A campaign on a two-worker LocalCluster: the cluster's rows equal the runs done in this
process; a worker killed mid-sweep still gives every row once; an interrupted sweep keeps its
rows and resumes without redoing them; the report re-runs rows and finds them identical."""

import json
import os
import signal

import pyarrow.parquet as pq
import pytest

from irtrack.closedloop.sweep.campaign import Campaign
from irtrack.closedloop.sweep.execute import run_sweep
from irtrack.closedloop.sweep.integrity import CHECKSUM
from irtrack.closedloop.sweep.report import write_report
from irtrack.closedloop.sweep.task import run_task

pytestmark = pytest.mark.slow

# 32 short runs (2 s each, FF and PID: no large BLAS kernels, so the rows done in this process
# equal the workers' bit for bit whatever this process's BLAS threading)
DOC = {"name": "tiny", "replicates": 4,
       "scenario": {"settle_s": 1.0, "duration_s": 2.0},
       "axes": {"controller": ["ff", "pid"], "omega_rad_s": [12.0], "disturbed": [False, True],
                "backlash_deg": [4.0, 8.0]}}


@pytest.fixture(scope="module")
def campaign():
    return Campaign.from_doc(DOC, "tiny")


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0", silence_logs=50)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def reference(campaign):
    return [run_task(campaign, i) for i in range(campaign.n_runs)]


def _rows(path):
    """The rows of a results file without their checksums (which run_task's rows lack)."""
    return [{k: v for k, v in r.items() if k != CHECKSUM} for r in pq.read_table(path).to_pylist()]


def _same(a: dict, b: dict) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)  # NaN == NaN


def test_cluster_rows_equal_the_runs_in_this_process(campaign, client, reference, tmp_path):
    out = tmp_path / "c.parquet"
    summary = run_sweep(campaign, out, client=client, progress=False, log=lambda s: None)
    assert summary.n_new == campaign.n_runs == 32 and not summary.failures
    rows = _rows(out)
    assert [r["index"] for r in rows] == list(range(32))
    assert all(_same(r, ref) for r, ref in zip(rows, reference, strict=True))


def test_a_worker_killed_mid_sweep_still_gives_every_row_once(campaign, client, reference,
                                                            tmp_path):
    """SIGKILL one of the two worker processes after 4 rows: its running task is run again
    elsewhere (the nanny restarts the worker); every run has one row, equal to the reference."""
    pids = list(client.run(os.getpid).values())
    killed = []

    def kill_one(n_new):
        if n_new == 4 and not killed:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

    out = tmp_path / "k.parquet"
    summary = run_sweep(campaign, out, client=client, progress=False, on_row=kill_one,
                        log=lambda s: None)
    assert killed and not summary.failures
    rows = _rows(out)
    assert [r["index"] for r in rows] == list(range(campaign.n_runs))
    assert all(_same(r, ref) for r, ref in zip(rows, reference, strict=True))
    client.wait_for_workers(2, timeout=60)


def test_an_interrupted_sweep_keeps_its_rows_and_resumes_without_redoing(campaign, client,
                                                                        reference, tmp_path):
    out = tmp_path / "i.parquet"

    def interrupt(n_new):
        if n_new == 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:
        run_sweep(campaign, out, client=client, progress=False, on_row=interrupt,
                  log=lambda s: None)
    assert info.value.summary.interrupted
    kept = {r["index"] for r in _rows(out)}
    assert len(kept) >= 6
    seen = []
    summary = run_sweep(campaign, out, client=client, progress=False, on_row=seen.append,
                        log=lambda s: None)
    assert summary.n_before == len(kept) and summary.n_new == campaign.n_runs - len(kept)
    assert len(seen) == summary.n_new
    rows = _rows(out)
    assert all(_same(r, ref) for r, ref in zip(rows, reference, strict=True))
    again = run_sweep(campaign, out, progress=False, log=lambda s: None)  # no cluster started
    assert again.n_new == 0 and again.workers == 0 and again.wall_s == 0.0


def test_report_tables_plots_and_rows_reproduced(campaign, client, tmp_path):
    out = tmp_path / "r.parquet"
    run_sweep(campaign, out, client=client, progress=False, log=lambda s: None)
    paths, text, verified = write_report(out, verify=4)
    names = sorted(p.name for p in paths)
    assert names == ["r.improvement_vs_backlash.png", "r.report.json", "r.report.md"]
    assert verified["ok"] and len(verified["indices"]) == 4
    doc = json.loads((tmp_path / "r.report.json").read_text())
    pid = next(e for e in doc["by_controller"] if e["controller"] == "pid")
    assert pid["runs"] == 16 and pid["plants"] == 2
    assert 0.0 <= pid["beats_ff_share_plants"] <= 1.0
    assert "| pid |" in text and "Idealisations:" in text


def test_a_cluster_without_workers_is_an_error_not_a_hang(campaign, tmp_path):
    """Every worker gone (e.g. none can import the project): one ConfigError after the grace
    period, the sweep resumable."""
    from dask.distributed import Client, LocalCluster

    from irtrack.closedloop.sweep import execute
    from irtrack.records.errors import ConfigError

    cluster = LocalCluster(n_workers=0, processes=False, dashboard_address=None)
    with Client(cluster) as empty:
        old = execute.NO_WORKERS_S
        try:
            execute.NO_WORKERS_S = 1.0
            with pytest.raises(ConfigError, match="no worker for 1 s"):
                run_sweep(campaign, tmp_path / "e.parquet", client=empty, progress=False,
                          log=lambda s: None)
        finally:
            execute.NO_WORKERS_S = old
    cluster.close()
