"""Shared by every test: Ctrl-C as Python sets it up in a terminal.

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
