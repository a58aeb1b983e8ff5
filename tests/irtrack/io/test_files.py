"""Outputs that lose nothing (irtrack.io.files): regular files only, backups, inputs refused,
all-or-nothing runs, no temporary left on failure or Ctrl-C; TOML errors named."""

import os

import pytest

from irtrack.io.files import Outputs, write_json
from irtrack.records.errors import CalibrationError, OutputError
from irtrack.records.file_safety import atomic_write, check_output, load_toml


def _text(value):
    return lambda tmp: tmp.write_text(value)


def test_existing_output_is_kept_as_a_backup(tmp_path):
    out = tmp_path / "m.csv"
    out.write_text("precious")
    backup = atomic_write(out, _text("new"))
    assert out.read_text() == "new" and backup.read_text() == "precious"
    assert atomic_write(out, _text("newer")).name == "m.csv.2.bak"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "m.csv.2.bak", "m.csv.bak"]


def test_symlink_device_and_folder_are_never_replaced(tmp_path):
    (tmp_path / "target").write_text("t")
    link = tmp_path / "link.csv"
    link.symlink_to(tmp_path / "target")
    with pytest.raises(OutputError, match="symbolic link"):
        atomic_write(link, _text("x"))
    assert link.is_symlink() and (tmp_path / "target").read_text() == "t"
    with pytest.raises(OutputError, match="not a regular file"):
        atomic_write("/dev/null", _text("x"))
    assert os.path.exists("/dev/null") and not os.path.isfile("/dev/null")
    with pytest.raises(OutputError, match="is a folder"):
        atomic_write(tmp_path, _text("x"))


def test_an_input_is_refused_as_output(tmp_path):
    cal = tmp_path / "cal.toml"
    cal.write_text("[cam_0]\n")
    with pytest.raises(OutputError, match="also an input"):
        check_output(tmp_path / "." / "cal.toml", "--out", [cal])
    assert cal.read_text() == "[cam_0]\n"


def test_failure_and_ctrl_c_leave_the_old_file_and_no_temporary(tmp_path):
    out = tmp_path / "s.json"
    out.write_text("old")

    def broken(tmp):
        tmp.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(out, broken)
    assert out.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["s.json"]


def test_outputs_of_one_run_are_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("old a")
    with pytest.raises(RuntimeError), Outputs() as out:
        out.write(a, _text("new a"))
        out.write(b, _text("new b"))
        raise RuntimeError("the run fails after staging")
    assert a.read_text() == "old a" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]
    with Outputs() as out:
        out.write(a, _text("new a"))
        out.write(b, _text("new b"))
        with pytest.raises(OutputError, match="twice"):
            out.write(tmp_path / "a.csv", _text("again"))
    assert a.read_text() == "new a" and b.read_text() == "new b"
    assert out.backups[a].read_text() == "old a"


def test_missing_folders_are_created_but_not_under_a_file(tmp_path):
    write_json(tmp_path / "new" / "dir" / "s.json", {"x": float("nan")})
    assert (tmp_path / "new" / "dir" / "s.json").read_text().strip() == '{\n  "x": null\n}'
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match="(?i)not a (folder|directory)"):
        write_json(tmp_path / "f" / "s.json", {})


@pytest.mark.parametrize("content, match", [
    (None, "does not exist"),
    ("folder", "is a folder"),
    ('[cam_0]\nsize = [1, 2\n', "not valid TOML"),
    (b"\xff\xfe\x00", "not valid TOML"),
])
def test_toml_failures_are_one_error_naming_the_file(tmp_path, content, match):
    path = tmp_path / "c.toml"
    if content == "folder":
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(CalibrationError, match=match) as info:
        load_toml(path, "calibration file", CalibrationError)
    assert str(path) in str(info.value)


def _make_once_or_read(path, log):
    """What own_calibration does: under made_once, make the file unless it is there."""
    import time

    from irtrack.io.files import made_once

    with made_once(path):
        if path.exists():
            log.put("read")
            return
        time.sleep(0.3)  # long enough that the other process arrives while this one makes
        path.write_text("made")
        log.put("made")


@pytest.mark.medium
def test_two_processes_making_one_file_take_turns(tmp_path):
    """made_once: of two processes that would make the same file at once, one makes it and
    the other finds it made (the lock file beside it is hidden)."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    log = ctx.Queue()
    path = tmp_path / "cache" / "c.toml"
    procs = [ctx.Process(target=_make_once_or_read, args=(path, log)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(10)
    assert sorted(log.get(timeout=1) for _ in procs) == ["made", "read"]
    assert path.read_text() == "made"
    assert sorted(p.name for p in path.parent.iterdir()) == [".c.toml.lock", "c.toml"]


def test_made_once_without_a_folder_it_can_make_leaves_the_error_to_the_write(tmp_path):
    """A cache folder that cannot be made (a file in the way): nothing is locked and the
    block runs; the write in it reports the problem."""
    from irtrack.io.files import made_once

    (tmp_path / "runs").write_text("a file")
    ran = []
    with made_once(tmp_path / "runs" / "c.toml"):
        ran.append(True)
    assert ran == [True]
