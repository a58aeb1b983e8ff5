"""Campaign results one can trust (issue 27): the results file proves what it holds (every
row group read, a checksum per row, no run twice) and a damaged one is never taken for
finished; --out is one sweep's alone; scheduler and dashboard addresses are checked and a
foreign or silent service is one line; a campaign the CLI would refuse is refused at load;
Ctrl-C and SIGTERM wait while a cluster starts or closes. No Dask cluster here."""

import copy
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from irtrack.cli.sweep import _finished
from irtrack.cli.sweep import main as sweep_main
from irtrack.closedloop.sweep.addresses import check_dashboard, check_scheduler, probe_scheduler
from irtrack.closedloop.sweep.campaign import Campaign
from irtrack.closedloop.sweep.execute import run_sweep
from irtrack.closedloop.sweep.guards import signals_deferred
from irtrack.closedloop.sweep.integrity import CHECKSUM, read_verified
from irtrack.closedloop.sweep.report import write_report
from irtrack.closedloop.sweep.store import ResultStore
from irtrack.closedloop.sweep.task import run_task
from irtrack.io.files import Terminated
from irtrack.records.errors import ConfigError, OutputError

DOC = {"name": "tiny", "replicates": 1,
       "scenario": {"settle_s": 1.0, "duration_s": 2.0},
       "axes": {"controller": ["ff", "pid"], "omega_rad_s": [12.0], "disturbed": [False, True]}}


@pytest.fixture(scope="module")
def campaign():
    return Campaign.from_doc(copy.deepcopy(DOC), "tiny")


@pytest.fixture(scope="module")
def rows(campaign):
    return [run_task(campaign, i) for i in range(campaign.n_runs)]


@pytest.fixture
def good(campaign, rows, tmp_path):
    """A finished results file of the 4 runs."""
    out = tmp_path / "r.parquet"
    store = ResultStore(out, campaign, flush_s=0.0)
    for row in rows:
        store.add(row)
    assert store.flush()
    return out


def test_a_finished_file_is_verified_row_by_row(campaign, good):
    verified = read_verified(good, campaign.n_runs)
    assert verified.checksummed and not verified.damage and set(verified.rows) == {0, 1, 2, 3}
    assert _finished(campaign.doc, good) == 4
    assert all(len(r[CHECKSUM]) == 64 for r in pq.read_table(good).to_pylist())


def test_damaged_data_pages_under_an_intact_footer_are_found_and_redone(campaign, good):
    """The issue's case: bytes flipped in the data pages (up to 200, from the rms_mm column's
    first page on), footer intact. Not 'finished'; the store drops the damaged rows (4 of 4),
    says so, and keeps the damaged file as .bak at its first write."""
    b = bytearray(good.read_bytes())
    meta = pq.read_metadata(good)
    column = pq.read_schema(good).get_field_index("rms_mm")
    start = meta.row_group(0).column(column).data_page_offset
    footer = len(b) - 8 - int.from_bytes(b[-8:-4], "little")
    for i in range(start, min(start + 200, footer)):
        b[i] ^= 255
    good.write_bytes(b)
    assert pq.read_metadata(good).num_rows == 4  # the footer still says 4 rows
    assert _finished(campaign.doc, good) is None
    store = ResultStore(good, campaign, flush_s=0.0)
    assert store.done == set() and "4 rows dropped" in store.damage
    assert "row groups unreadable" in store.damage and "\n" not in store.damage
    with pytest.raises(ConfigError, match="is damaged: .*redo the damaged runs"):
        write_report(good, verify=0)
    store.flush(force=True)
    assert good.with_name("r.parquet.bak").read_bytes() == bytes(b)


def test_a_value_changed_without_its_checksum_is_damage(campaign, good):
    table = pq.read_table(good)
    rms = table.column("rms_mm").to_pylist()
    rms[2] += 1e-9
    changed = table.set_column(table.schema.get_field_index("rms_mm"), "rms_mm",
                               pa.array(rms, pa.float64()))
    pq.write_table(changed, good)
    verified = read_verified(good, campaign.n_runs)
    assert verified.damage == ["run 2: checksum does not match its values"]
    assert set(verified.rows) == {0, 1, 3} and _finished(campaign.doc, good) is None


def test_duplicated_run_keys_are_rejected(campaign, good):
    """The issue's case: every row a copy of run 0. No copy is trusted: all 4 dropped."""
    table = pq.read_table(good)
    pq.write_table(pa.concat_tables([table.slice(0, 1)] * 4), good)
    verified = read_verified(good, campaign.n_runs)
    assert verified.rows == {} and verified.n_damaged == 4
    assert verified.damage == ["1 run key found more than once (run 0, 4 copies)"]
    assert _finished(campaign.doc, good) is None
    assert "4 rows dropped" in ResultStore(good, campaign).damage


def test_a_second_sweep_on_one_out_is_refused(campaign, good):
    """Another process holds --out's lock: run_sweep refuses before it reads or connects."""
    lock = good.with_name(f".{good.name}.lock")
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'a');"
         " fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)",
         str(lock)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputError, match="is being written by another process"):
            run_sweep(campaign, good, client=object(), log=lambda s: None)
    finally:
        holder.kill()
        holder.wait()
    summary = run_sweep(campaign, good, client=object(), log=lambda s: None)  # free again
    assert summary.n_new == 0 and summary.n_rows == 4


@pytest.mark.parametrize("text", ["not an address!!", "gopher://x:1", "", "tcp://h", "h:0",
                                  "tcp://999.1.1.1:8786", "tcp://h:70000", "tcp://:8786"])
def test_malformed_scheduler_addresses_are_refused(text):
    with pytest.raises(ConfigError, match="expected tcp://HOST:PORT"):
        check_scheduler(text)


@pytest.mark.parametrize("text", ["nonsense", "999.1.1.1:8787", "127.0.0.1:99999", "", ":x"])
def test_malformed_dashboard_addresses_are_refused(text):
    with pytest.raises(ConfigError, match="expected HOST:PORT with a port 0..65535"):
        check_dashboard(text)


def test_good_addresses_pass():
    assert check_scheduler("10.0.0.5:8786") == "tcp://10.0.0.5:8786"
    assert check_scheduler("tls://node-1.lab:8786") == "tls://node-1.lab:8786"
    assert check_scheduler("tcp://[::1]:8786") == "tcp://[::1]:8786"
    assert check_dashboard(":0") == ":0" and check_dashboard("localhost:8787")


def _server(reply: bytes | None):
    """A TCP server on 127.0.0.1 that accepts and sends `reply` (None: says nothing)."""
    sock = socket.create_server(("127.0.0.1", 0))
    held = []

    def serve():
        while True:
            try:
                conn, _ = sock.accept()
            except OSError:
                return
            held.append(conn)
            if reply is not None:
                conn.sendall(reply)
                conn.close()

    threading.Thread(target=serve, daemon=True).start()
    return sock, f"tcp://127.0.0.1:{sock.getsockname()[1]}"


@pytest.mark.medium
def test_a_silent_service_is_refused_within_the_timeout():
    """Accepts the connection, never answers: refused once the 1 s asked has passed."""
    sock, address = _server(None)
    try:
        with pytest.raises(ConfigError, match="did not answer within 1 s"):
            probe_scheduler(address, 1.0)
    finally:
        sock.close()


@pytest.mark.medium
def test_a_foreign_service_is_refused_in_one_line():
    """An HTTP server answering 400: Dask reads its bytes as a frame length of exbibytes; that
    is one ConfigError naming the service as not Dask."""
    sock, address = _server(b"HTTP/1.0 400 Bad Request\r\nContent-Type: text/html\r\n\r\n" * 4)
    try:
        with pytest.raises(ConfigError, match="is not a Dask scheduler") as err:
            probe_scheduler(address, 5.0)
        assert "\n" not in str(err.value)
    finally:
        sock.close()


def test_a_dask_scheduler_passes_the_probe():
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        probe_scheduler(cluster.scheduler_address, 10.0)


@pytest.mark.parametrize("argv, words", [
    (["smoke", "--out", "x.parquet", "--scheduler", ""], ["--scheduler ''"]),
    (["smoke", "--out", "x.parquet", "--scheduler", "", "--workers", "2"], ["drop one"]),
    (["smoke", "--out", "x.parquet", "--dashboard", "127.0.0.1:99999"], ["--dashboard"]),
    (["smoke", "--out", "x.parquet", "--connect-timeout", "5"], ["--connect-timeout bounds"]),
    (["smoke", "--out", "x.parquet", "--scheduler", "tcp://h:1", "--connect-timeout", "0"],
     ["--connect-timeout 0: expected seconds > 0"]),
    (["smoke", "--out", "x.parquet", "--scheduler", "tcp://h:1", "--connect-timeout", "nan"],
     ["--connect-timeout nan"]),
    (["--report", "r.parquet", "--connect-timeout", "5"], ["give it alone"]),
])
def test_bad_sweep_options_are_one_line_and_status_2(argv, words, tmp_path, monkeypatch,
                                                     one_line):
    monkeypatch.chdir(tmp_path)
    assert sweep_main(argv) == 2
    one_line(*words)


@pytest.mark.parametrize("change, words", [
    ({"duration_s": 4.0, "omega": 3.0}, ["duration_s 4 must cover settle_s 1", "4.19 s",
                                         "5 or more"]),
    ({"backlash_deg": [1e308]}, ["backlash_width_deg must be within +-360"]),
    ({"noise_mm": [1e300]}, ["noise_mm <= 100"]),
])
def test_a_campaign_the_cli_would_refuse_is_refused_at_load(change, words):
    """The issue's too-short campaign (duration 4 s, settle 1 s, omega 3 rad/s: the steady
    window holds no whole reference cycle) and an absurd plant value: ConfigError at load, as
    irtrack-run --scenario refuses the same values, before any worker runs."""
    doc = copy.deepcopy(DOC)
    if "duration_s" in change:
        doc["scenario"]["duration_s"] = change["duration_s"]
        doc["axes"]["omega_rad_s"] = [change["omega"]]
    else:
        doc["axes"].update(change)
    with pytest.raises(ConfigError) as err:
        Campaign.from_doc(doc, "c.toml")
    for word in words:
        assert word in str(err.value)


@pytest.mark.parametrize("sig, kind", [(signal.SIGINT, KeyboardInterrupt),
                                       (signal.SIGTERM, Terminated)])
@pytest.mark.medium
def test_a_signal_waits_for_the_end_of_a_deferred_block(sig, kind):
    done = []
    with pytest.raises(kind):
        with signals_deferred():
            os.kill(os.getpid(), sig)
            time.sleep(0.2)
            done.append(True)  # the block was not cut
    assert done == [True]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_library_s_multi_line_message_is_one_line(tmp_path, one_line):
    """A file pyarrow reads but is no results file, and one it cannot read: --report says so
    in one line (pyarrow's own messages run over lines)."""
    from irtrack.records.errors import one_line as join

    assert join("Invalid: a\n  b\n\nc") == "Invalid: a b c"
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"PAR1" + bytes(range(256)) * 4 + b"PAR1")
    assert sweep_main(["--report", str(junk)]) == 2
    one_line("is not a readable Parquet file")
    pq.write_table(pa.table({"x": [1, 2]}), tmp_path / "other.parquet")
    assert sweep_main(["--report", str(tmp_path / "other.parquet")]) == 2
    one_line("holds no irtrack-sweep rows")
