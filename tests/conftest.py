"""Shared by every test: Ctrl-C as Python sets it up in a terminal; the check of a
command's one-line error (`one_line`); a folder nobody may write into (`readonly_dir`); BLAS
on one thread, as every loop of the package runs it (closedloop.sim.loop.one_blas_thread).

A shell that starts pytest in the background (nohup, `&` in a script) leaves SIGINT ignored,
and Python then installs no KeyboardInterrupt handler: the tests that raise SIGINT to check a
command's interrupt path would see nothing happen. Each test starts with Python's own handler
and the previous one is put back after it.
"""

import os
import shutil
import signal
import subprocess

import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(autouse=True, scope="session")
def one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield


@pytest.fixture(autouse=True)
def python_sigint_handler():
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.fixture
def one_line(capsys):
    """one_line(*words) -> the line: what the command printed on stderr is one line (blank
    lines aside) holding every word, and nothing printed is a traceback."""
    def check(*words: str) -> str:
        captured = capsys.readouterr()
        lines = [ln for ln in captured.err.splitlines() if ln.strip()]
        assert len(lines) == 1, captured.err
        assert "Traceback" not in captured.err + captured.out
        for word in words:
            assert word in lines[0], lines[0]
        return lines[0]
    return check


@pytest.fixture
def readonly_dir(tmp_path):
    """A folder nobody may write into: chmod 555, and for root (who ignores modes) the
    immutable attribute."""
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    immutable = os.geteuid() == 0 and shutil.which("chattr") is not None and subprocess.run(
        ["chattr", "+i", str(folder)], capture_output=True).returncode == 0
    if os.geteuid() == 0 and not immutable:
        folder.chmod(0o755)
        pytest.skip("root ignores file modes and chattr is not available here")
    yield folder
    if immutable:
        subprocess.run(["chattr", "-i", str(folder)])
    folder.chmod(0o755)
