"""Shared by every test: Ctrl-C as Python sets it up in a terminal, and the check of a
command's one-line error (`one_line`).

A shell that starts pytest in the background (nohup, `&` in a script) leaves SIGINT ignored,
and Python then installs no KeyboardInterrupt handler: the tests that raise SIGINT to check a
command's interrupt path would see nothing happen. Each test starts with Python's own handler
and the previous one is put back after it.
"""

import signal

import pytest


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
