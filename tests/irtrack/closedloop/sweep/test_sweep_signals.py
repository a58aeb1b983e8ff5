"""Ctrl-C and SIGTERM at each phase of irtrack-sweep on a one-worker LocalCluster (issue 27):
while the cluster starts, while it runs, and again while it closes. Ctrl-C goes to the whole
process group, as a terminal sends it (the workers too); each case is one line on stderr,
exit 130 / 143, no traceback from the client, the workers or atexit, and the rows kept said
as the file holds them. The campaign is long enough (80 runs, ~20 s on one idle worker) that
each signal meant for the running sweep meets it running, on a quiet machine too."""

import os
import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest

pytestmark = pytest.mark.slow

CAMPAIGN = """name = "signals"
replicates = 20
[scenario]
settle_s = 1.0
duration_s = 2.0
[axes]
controller = ["ff", "pid"]
omega_rad_s = [12.0]
disturbed = [false, true]
"""


def _sweep(tmp_path):
    (tmp_path / "c.toml").write_text(CAMPAIGN)
    return subprocess.Popen(
        [sys.executable, "-m", "irtrack.cli.sweep", "c.toml", "--out", "r.parquet",
         "--workers", "1", "--no-progress", "--dashboard", "127.0.0.1:0"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)


def _wait_for(proc, words: str) -> None:
    for line in proc.stdout:
        if words in line:
            return
    raise AssertionError(f"no line with {words!r}; stderr: {proc.stderr.read()}")


def _end(proc) -> tuple[int, list[str]]:
    _, err = proc.communicate(timeout=120)
    return proc.returncode, [ln for ln in err.splitlines() if ln.strip()]


def test_ctrl_c_while_the_cluster_starts(tmp_path):
    proc = _sweep(tmp_path)
    _wait_for(proc, "signals: 80 runs")  # the campaign is loaded: the cluster starts now
    time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGINT)
    status, err = _end(proc)
    assert status == 130 and len(err) == 1, "\n".join([f"exit {status}", *err])
    assert "interrupted" in err[0] and "0 rows kept" in err[0]


def test_ctrl_c_while_it_runs_and_again_while_it_closes(tmp_path):
    proc = _sweep(tmp_path)
    _wait_for(proc, "runs to do")
    time.sleep(3.0)
    os.killpg(proc.pid, signal.SIGINT)
    time.sleep(0.3)
    os.killpg(proc.pid, signal.SIGINT)  # while the tasks are cancelled and the cluster closes
    status, err = _end(proc)
    assert status == 130 and len(err) == 1, "\n".join([f"exit {status}", *err])
    kept = pq.read_metadata(tmp_path / "r.parquet").num_rows if (
        tmp_path / "r.parquet").exists() else 0
    assert f"{kept} rows kept" in err[0]


def test_sigterm_while_it_runs(tmp_path):
    proc = _sweep(tmp_path)
    _wait_for(proc, "runs to do")
    time.sleep(2.0)
    os.kill(proc.pid, signal.SIGTERM)
    status, err = _end(proc)
    assert status == 143 and len(err) == 1, "\n".join([f"exit {status}", *err])
    assert "terminated (SIGTERM)" in err[0]
