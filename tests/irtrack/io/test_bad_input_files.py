"""Bad inputs at the level of files and values (irtrack.records.file_safety, irtrack.io.files,
irtrack.records.values): text inputs that are binary or not UTF-8, temporaries left by a
process that dies, SIGTERM raised like Ctrl-C, an output that stops being writable before the
commit, and the typed value checks every TOML reader uses."""

import math
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from irtrack.io.files import Outputs, Terminated, interrupt_status, sigterm_as_interrupt
from irtrack.records.errors import ConfigError, OutputError
from irtrack.records.file_safety import check_folder, check_output, read_text
from irtrack.records.values import flag, number, numbers, text


@pytest.mark.parametrize("content, match", [
    (None, "does not exist"),
    ("folder", "is a folder"),
    (os.urandom(64) + b"\x00" + os.urandom(64), "binary file"),
    ("frame,camera\n0,cam0\n".encode("utf-16"), "UTF-16"),
    (b"frame,camera\n0,cam\xe90\n", "not UTF-8"),
])
def test_text_inputs_that_are_not_utf8_text_are_one_error(tmp_path, content, match):
    path = tmp_path / "d.csv"
    if content == "folder":
        path.mkdir()
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(ConfigError, match=match) as info:
        read_text(path, "detections CSV", ConfigError)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_text_input_with_a_byte_order_mark_reads(tmp_path):
    path = tmp_path / "d.csv"
    path.write_bytes(b"\xef\xbb\xbfframe,camera\n")
    assert read_text(path, "CSV") == "frame,camera\n"


def _run(code: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd,
                          capture_output=True, text=True, timeout=60)


def test_a_temporary_is_removed_when_the_process_dies_of_an_exception(tmp_path):
    """An uncaught exception (what Ctrl-C is in a command that does not catch it) between
    staging and commit leaves no .NAME.tmpPID behind; the old file stays."""
    (tmp_path / "r.rrd").write_text("old")
    result = _run("""
        from pathlib import Path
        from irtrack.records.file_safety import temporary_path
        tmp = temporary_path(Path("r.rrd"))
        tmp.write_text("half a recording")
        raise KeyboardInterrupt
    """, tmp_path)
    assert result.returncode != 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.rrd"]
    assert (tmp_path / "r.rrd").read_text() == "old"


def test_a_forked_worker_leaves_its_parents_temporaries_alone(tmp_path):
    result = _run("""
        import os, sys
        from pathlib import Path
        from irtrack.records.file_safety import discard, temporary_path
        tmp = temporary_path(Path("out.csv"))
        tmp.write_text("staged by the parent")
        pid = os.fork()
        if pid == 0:
            sys.exit(0)  # the child's exit handlers run
        os.waitpid(pid, 0)
        print(tmp.exists())
        discard(tmp)
    """, tmp_path)
    assert result.stdout.strip() == "True" and not list(tmp_path.iterdir())


def test_sigterm_raises_terminated_like_ctrl_c_and_the_handler_is_restored():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt) as info, sigterm_as_interrupt():
        signal.raise_signal(signal.SIGTERM)  # to this thread: handled at once
        for _ in range(1000):  # the handler runs between bytecodes
            pass
    assert isinstance(info.value, Terminated) and interrupt_status(info.value) == 143
    assert interrupt_status(KeyboardInterrupt()) == 130
    assert signal.getsignal(signal.SIGTERM) == before


def test_an_output_that_became_a_folder_before_the_commit_commits_nothing(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("old a")
    with pytest.raises(OutputError, match="is a folder"), Outputs() as out:
        out.write(a, lambda tmp: tmp.write_text("new a"))
        out.write(b, lambda tmp: tmp.write_text("new b"))
        b.mkdir()  # another process took the name
    assert a.read_text() == "old a" and b.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "b.csv"]


@pytest.mark.parametrize("value, kwargs, ok", [
    (3, {}, True), (2.5, {}, True), (np.float32(1.0), {}, True),
    (True, {}, False), ("3", {}, False), (math.nan, {}, False), (math.inf, {}, False),
    (10 ** 400, {}, False), ([1.0], {}, False), (None, {}, False),
    (2.0, {"integer": True}, True), (2.5, {"integer": True}, False),
    (0.0, {"above": 0}, False), (-1, {"low": 0}, False), (1e9, {"high": 1e6}, False),
])
def test_number_accepts_finite_numbers_only(value, kwargs, ok):
    if ok:
        assert number(value, "f.toml key", **kwargs) == value
    else:
        with pytest.raises(ConfigError, match=r"f\.toml key: expected .*; fix it") as info:
            number(value, "f.toml key", error=ConfigError, fix="fix it", **kwargs)
        assert "found" in str(info.value)


@pytest.mark.parametrize("value, shape, ok", [
    ([1, 2, 3], (3,), True), ([[1, 0], [0, 1]], (2, 2), True), ([[1], [2, 3]], (2, None), False),
    ([1, 2], (3,), False), (5, (3,), False), (["1", "2", "3"], (3,), False),
    ([1, True, 3], (3,), False), ([1, math.nan, 3], (3,), False), ([[1, 2], [3]], (2, 2), False),
    ([], (None,), True), ([1, 2], (None,), True),
])
def test_numbers_checks_shape_type_and_finiteness(value, shape, ok):
    if ok:
        assert numbers(value, shape, "x").dtype == np.float64
    else:
        with pytest.raises(ConfigError, match="x: expected"):
            numbers(value, shape, "x", error=ConfigError)


def test_text_and_flag():
    assert text("a", "k", choices=("a", "b")) == "a" and flag(False, "k") is False
    for bad in ("", 5, None, ["a"]):
        with pytest.raises(ConfigError, match="k: expected a non-empty string"):
            text(bad, "k", error=ConfigError)
    with pytest.raises(ConfigError, match="expected one of 'a', 'b', found 'c'"):
        text("c", "k", choices=("a", "b"), error=ConfigError)
    for bad in ("yes", 1, 0.0):
        with pytest.raises(ConfigError, match="expected true or false"):
            flag(bad, "k", error=ConfigError)


def test_a_read_only_folder_is_found_before_any_work(readonly_dir):
    """Modes alone do not tell (root, an immutable folder, a read-only mount): creating a
    file is tried, and nothing is left of the try."""
    with pytest.raises(OutputError, match="not writable"):
        check_output(readonly_dir / "m.csv", "--out")
    with pytest.raises(OutputError, match="not writable"):
        check_folder(readonly_dir / "figs", "--plots")
    with pytest.raises(OutputError, match="not writable"):
        check_folder(readonly_dir, "--plots")
    assert not list(readonly_dir.iterdir())


def test_check_folder_takes_folders_new_or_existing_and_nothing_else(tmp_path):
    assert check_folder(tmp_path / "new" / "figs") == tmp_path / "new" / "figs"
    assert check_folder(tmp_path) == tmp_path
    (tmp_path / "f").write_text("x")
    for bad in (tmp_path / "f", "/dev/null"):
        with pytest.raises(OutputError, match="is not a folder"):
            check_folder(bad, "--plots")
    (tmp_path / "dangling").symlink_to(tmp_path / "missing")
    with pytest.raises(OutputError, match="is not a folder"):
        check_folder(tmp_path / "dangling")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "f"]
