"""irtrack-run's input files and output paths under hostile input (irtrack.cli.run_inputs):
a scenario TOML with wrong types or values, a calibration that is not of the simulated rig,
--plots that is not a folder; each exit 2 with one line naming the file and the field, before
any run starts."""

import math
import os
import signal

import numpy as np
import pytest
import tomli_w

from irtrack.cli.run import main
from irtrack.cli.run_inputs import check_calibration_file
from irtrack.records.camera import rodrigues_from_rotation, rotation_from_rodrigues
from irtrack.records.errors import CalibrationError
from synthetic_data.smartx_rig import default_rig


@pytest.mark.parametrize("text, words", [
    ("omega_rad_s = '3'\n", ["omega_rad_s: expected a finite number > 0", "'3'"]),
    ("omega_rad_s = inf\n", ["omega_rad_s", "inf"]),
    ("omega_rad_s = 1e9\n", ["omega_rad_s", "<= 188.5"]),
    ("duration_s = inf\n", ["duration_s", "<= 3600"]),
    ("duration_s = nan\n", ["duration_s", "nan"]),
    ("duration_s = '9'\n", ["duration_s", "'9'"]),
    ("amplitude_mm = 1000.0\n", ["amplitude_mm", "<= 20"]),
    ("seed = -1\n", ["seed: expected an integer >= 0"]),
    ("seed = 1.5\n", ["seed: expected an integer"]),
    ("seed = 'a'\n", ["seed"]),
    ("settle_s = -1.0\n", ["settle_s", ">= 0"]),
    ("settle_s = nan\n", ["settle_s"]),
    ("disturbed = 'yes'\n", ["disturbed: expected true or false"]),
    ("steady_cycles = 1000000\n", ["steady_cycles", "<= 10000"]),
    ("steady_cycles = 10000\nomega_rad_s = 1.0\n", ["s run", "<= 3600"]),
    ("disturbance_on_s = nan\n", ["disturbance_on_s"]),
    ("disturbance_off_s = nan\n", ["disturbance_off_s", "inf = never"]),
    ("dark_at_s = -3.0\n", ["dark_at_s", ">= 0"]),
    ("sensor = [1]\n", ["sensor: expected a string"]),
    ("controller = 5\n", ["controller: expected a string"]),
    ("[omega_rad_s]\nx = 1\n", ["omega_rad_s: expected a finite number"]),
    ("omega_rad_s = 3.0\nduration_s = ", ["not valid TOML"]),
])
def test_bad_scenario_file_is_one_line_naming_file_and_key(tmp_path, one_line, text, words):
    path = tmp_path / "sc.toml"
    path.write_text(text)
    assert main(["--sensor", "model", "--scenario", str(path)]) == 2
    one_line(str(path), *words)


def _calibration(tmp_path, edit):
    doc = default_rig().to_toml_dict()
    edit(doc)
    path = tmp_path / "cal.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


def _move(doc, mm=150.0):
    for key, table in doc.items():
        if key.startswith("cam_"):
            table["translation"] = [t + mm for t in table["translation"]]


def _one_pose(doc):
    for key, table in doc.items():
        if key.startswith("cam_"):
            table["rotation"], table["translation"] = (doc["cam_0"]["rotation"],
                                                       doc["cam_0"]["translation"])


@pytest.mark.parametrize("edit, words", [
    (lambda d: d["cam_0"].__setitem__("size", 512), ["[cam_0] size", "512"]),
    (lambda d: d["cam_0"]["matrix"][0].__setitem__(0, math.nan), ["[cam_0] matrix"]),
    (lambda d: d["cam_1"].__setitem__("name", "cam0"), ["repeated: cam0"]),
    (lambda d: d["cam_2"].__setitem__("name", "camX"), ["do not match the rig"]),
    (lambda d: d["cam_0"].__setitem__("size", [1024, 1024]), ["1024x1024", "2048x2048"]),
    (_move, ["does not describe the simulated rig", "px of reprojection error"]),
    (_one_pose, ["does not describe the simulated rig"]),
])
def test_a_calibration_that_is_not_of_the_simulated_rig_is_refused_before_the_run(
        tmp_path, one_line, edit, words):
    path = _calibration(tmp_path, edit)
    assert main(["--calibration", str(path), "--duration-s", "9"]) == 2
    one_line(str(path), *words)


def test_a_truncated_calibration_is_one_line(tmp_path, one_line):
    path = _calibration(tmp_path, lambda d: None)
    path.write_text(path.read_text()[:300])
    assert main(["--calibration", str(path), "--duration-s", "9"]) == 2
    one_line(str(path), "not valid TOML")


def test_the_true_rig_and_one_in_another_world_frame_pass(tmp_path):
    """A calibration of the rig in any world frame triangulates its own views exactly."""
    check_calibration_file(_calibration(tmp_path, lambda d: None))
    rig = default_rig()
    Q, d = rotation_from_rodrigues([0.1, -0.2, 0.3]), np.array([10.0, -5.0, 3.0])
    # world' = Q world + d: x_cam = R Q^T (world' - d) + t
    shifted = rig.replace_cameras([c.with_pose(
        rodrigues_from_rotation(c.R_camera_from_world @ Q.T),
        c.tvec_mm - c.R_camera_from_world @ Q.T @ d) for c in rig])
    shifted.save(tmp_path / "shifted.toml")
    check_calibration_file(tmp_path / "shifted.toml")
    with pytest.raises(CalibrationError, match="another rig's"):
        check_calibration_file(_calibration(tmp_path, lambda d: _move(d, 20.0)))


def test_a_scenario_naming_a_bad_calibration_is_refused(tmp_path, one_line):
    cal = _calibration(tmp_path, _move)
    scenario = tmp_path / "sc.toml"
    scenario.write_text(f"sensor = 'vision'\ncalibration = '{cal}'\n")
    assert main(["--scenario", str(scenario)]) == 2
    one_line(f"scenario {scenario}: calibration", "does not describe")


@pytest.mark.parametrize("make, words", [
    (lambda p: p.write_text("x"), ["is not a folder"]),
    (lambda p: p.symlink_to(p.parent / "missing"), ["is not a folder"]),
])
def test_plots_that_is_not_a_folder_is_refused(tmp_path, one_line, make, words):
    plots = tmp_path / "figs"
    make(plots)
    assert main(["--sensor", "model", "--duration-s", "9", "--plots", str(plots)]) == 2
    one_line(*words)


def test_plots_on_a_device_and_json_equal_to_rrd_are_refused(tmp_path, one_line):
    assert main(["--sensor", "model", "--duration-s", "9", "--plots", "/dev/null"]) == 2
    one_line("/dev/null is not a folder")
    same = str(tmp_path / "x")
    assert main(["--calibration", "true", "--duration-s", "9", "--rrd", same, "--json",
                 same]) == 2
    one_line("--json and --rrd are the same file")


def test_processes_beyond_the_machine_are_refused(one_line):
    assert main(["--sensor", "model", "--seeds", "2", "--processes", "100000"]) == 2
    one_line("--processes 100000: expected 1 to 256")


def test_a_camera_that_would_go_dark_after_the_run_is_refused(one_line):
    assert main(["--calibration", "true", "--duration-s", "9", "--dark-camera",
                 "cam0@1e9"]) == 2
    one_line("the run ends at 9 s", "cam0 would never go dark")


def _precious(folder):
    """An existing JSON and recording in `folder`: their bytes, to check nothing is lost."""
    (folder / "x.json").write_text('{"keep": 1}\n')
    (folder / "x.rrd").write_bytes(b"an older recording")
    return {"x.json": b'{"keep": 1}\n', "x.rrd": b"an older recording"}


def _untouched(folder, precious):
    """Only the files that were there, with their bytes: no temporary, no backup, no partial
    output."""
    assert sorted(p.name for p in folder.iterdir()) == sorted(precious)
    for name, data in precious.items():
        assert (folder / name).read_bytes() == data


VISION_RUN = ["--calibration", "true", "--omega", "12", "--duration-s", "7"]


@pytest.mark.parametrize("sig, status, word", [
    (signal.SIGTERM, 143, "terminated (SIGTERM)"),
    (signal.SIGINT, 130, "interrupted"),
])
@pytest.mark.medium
def test_a_signal_during_a_vision_run_leaves_no_recording_temporary(
        tmp_path, one_line, monkeypatch, sig, status, word):
    """Stopped inside the closed loop (the recording's temporary file open): one line, the
    exit status of the signal, the old JSON and recording as they were, nothing else."""
    import irtrack.closedloop.experiments.runner as runner

    precious = _precious(tmp_path)

    def stopped(*args, **kwargs):
        assert any(".x.rrd.tmp" in p.name for p in tmp_path.iterdir())  # the recording's
        signal.raise_signal(sig)

    monkeypatch.setattr(runner, "run_case", stopped)
    argv = VISION_RUN + ["--rrd", str(tmp_path / "x.rrd"), "--json", str(tmp_path / "x.json")]
    assert main(argv) == status
    one_line(f"irtrack-run: {word}; no output was written")
    _untouched(tmp_path, precious)


@pytest.mark.medium
def test_a_signal_while_the_outputs_are_written_writes_none_of_them(
        tmp_path, one_line, monkeypatch):
    """SIGTERM while the JSON is half written, after the run and its recording finished: the
    recording is not renamed into place either (the outputs are all or none)."""
    import irtrack.cli.run as run

    precious = _precious(tmp_path)

    def writer(doc):
        def write(tmp):
            tmp.write_text('{"half": ')
            signal.raise_signal(signal.SIGTERM)
        return write

    monkeypatch.setattr(run, "json_writer", writer)
    argv = VISION_RUN + ["--rrd", str(tmp_path / "x.rrd"), "--json", str(tmp_path / "x.json")]
    assert main(argv) == 143
    one_line("irtrack-run: terminated (SIGTERM); no output was written")
    _untouched(tmp_path, precious)


def test_a_signal_in_a_model_run_is_one_line(tmp_path, one_line, monkeypatch):
    import irtrack.cli.run as run

    def stopped(*args, **kwargs):
        signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(run, "run_case", stopped)
    assert main(["--sensor", "model", "--duration-s", "9", "--json",
                 str(tmp_path / "s.json")]) == 130
    one_line("irtrack-run: interrupted; no output was written")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option", ["--json", "--rrd"])
def test_an_output_that_is_a_folder_or_an_input_is_one_line(tmp_path, one_line, option):
    folder = tmp_path / "adir"
    folder.mkdir()
    assert main(VISION_RUN + [option, str(folder)]) == 2
    one_line(f"{option} {folder} is a folder")
    scenario = tmp_path / "sc.toml"
    scenario.write_text("sensor = 'vision'\ncalibration = 'true'\nduration_s = 9.0\n")
    assert main(["--scenario", str(scenario), option, str(scenario)]) == 2
    one_line("is also an input of this run")
    assert scenario.read_text().startswith("sensor")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_an_output_in_a_read_only_folder_is_one_line(tmp_path, one_line):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        assert main(["--sensor", "model", "--duration-s", "9", "--json",
                     str(folder / "s.json")]) == 2
        one_line("not writable")
    finally:
        folder.chmod(0o755)


def test_a_worker_forked_during_a_command_leaves_ctrl_c_to_the_command():
    """--table's pool workers: Ctrl-C (sent by the terminal to every process of the group) is
    ignored there, SIGTERM (the pool's terminate) ends them without a traceback; a process
    forked outside a command keeps Python's handlers."""
    from irtrack.io.files import sigterm_as_interrupt

    def child_handlers() -> int:
        pid = os.fork()
        if pid == 0:
            quiet = (signal.getsignal(signal.SIGINT) is signal.SIG_IGN
                     and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL)
            os._exit(1 if quiet else 0)
        return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])

    with sigterm_as_interrupt():
        assert child_handlers() == 1
    assert child_handlers() == 0


@pytest.mark.medium
def test_an_interrupted_run_removes_the_plots_folder_it_made(tmp_path, one_line, monkeypatch):
    """Ctrl-C while the PNGs are saved: no PNG, no temporary, and no empty --plots folder."""
    import matplotlib.figure

    def savefig(self, *args, **kwargs):
        signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    argv = ["--sensor", "model", "--disturbance", "off", "--duration-s", "9", "--plots",
            str(tmp_path / "figs" / "run1"), "--json", str(tmp_path / "s.json")]
    assert main(argv) == 130
    one_line("irtrack-run: interrupted; no output was written")
    assert list(tmp_path.iterdir()) == []


def _status(main_fn, argv) -> int:
    """A command's exit status, whether its main returns it or exits with it."""
    try:
        return main_fn(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize("command, argv, words", [
    ("irtrack.cli.run", ["--seed", "abc"], ["argument --seed: invalid int value: 'abc'"]),
    ("irtrack.cli.run", ["--bogus"], ["unrecognized arguments: --bogus"]),
    ("irtrack.cli.serve", ["--fps", "x"], ["argument --fps: invalid float value: 'x'"]),
    ("irtrack.cli.track", ["--fps", "1"], ["give the frames to track: --frames DIR"]),
    ("irtrack.cli.sweep", ["--workers", "two"], ["argument --workers: invalid int value"]),
    ("calibration.cli", ["--image-size"], ["argument --image-size: expected one argument"]),
    ("synthetic_data.cli", ["--frames", "-"], ["argument --frames"]),
])
def test_every_command_s_usage_error_is_one_line_with_a_help_pointer(one_line, command, argv,
                                                                       words):
    import importlib

    module = importlib.import_module(command)
    assert _status(module.main, argv) == 2
    one_line(*words, "--help)")


@pytest.mark.parametrize("sig, status, word", [
    (signal.SIGTERM, 143, "terminated (SIGTERM)"),
    (signal.SIGINT, 130, "interrupted"),
])
def test_a_signal_while_a_command_loads_is_one_line(sig, status, word):
    """files.loading, around a command's imports: the line and the status of the signal at
    once (an interrupt that a library's import would swallow cannot be lost)."""
    import subprocess
    import sys

    code = ("import os, signal, sys, time\n"
            "sys.argv[0] = '/usr/bin/irtrack-run'\n"
            "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "from irtrack.io.files import loading\n"
            "with loading('irtrack-run'):\n"
            f"    try:\n        signal.raise_signal({int(sig)})\n"
            "    except BaseException:\n        pass  # a library that swallows it\n"
            "    time.sleep(5)\n"
            "print('went on')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == status
    assert proc.stderr.strip().splitlines() == [f"irtrack-run: {word}; nothing was written"]
    assert proc.stdout == ""


@pytest.mark.parametrize("option", ["--scenario", "--plant", "--calibration"])
def test_an_input_that_is_a_device_or_a_fifo_is_one_line_not_a_hang(tmp_path, one_line, option):
    """/dev/zero never ends (it filled the memory), a FIFO blocks: refused before reading."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path in ("/dev/zero", str(fifo)):
        argv = ["--sensor", "vision" if option == "--calibration" else "model",
                "--duration-s", "9", option, path]
        assert main(argv) == 2
        one_line(f"{path} is not a regular file")


@pytest.mark.medium
def test_an_output_taken_during_the_run_fails_in_one_line_and_writes_none(
        tmp_path, one_line, monkeypatch):
    """--json became a folder while the loop ran: one line, exit 2, and the recording that
    finished is not renamed into place either (no temporary left)."""
    import irtrack.closedloop.experiments.runner as runner

    precious = {"x.rrd": b"an older recording"}
    (tmp_path / "x.rrd").write_bytes(precious["x.rrd"])
    real = runner.run_case

    def run_case(*args, **kwargs):
        (tmp_path / "x.json").mkdir()
        return real(*args, **kwargs)

    monkeypatch.setattr(runner, "run_case", run_case)
    argv = VISION_RUN + ["--rrd", str(tmp_path / "x.rrd"), "--json", str(tmp_path / "x.json")]
    assert main(argv) == 2
    one_line(f"--json {tmp_path / 'x.json'} is a folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json", "x.rrd"]
    assert (tmp_path / "x.rrd").read_bytes() == precious["x.rrd"]


@pytest.mark.parametrize("option", ["--json", "--rrd"])
def test_the_calibration_a_scenario_names_is_an_input_too(tmp_path, one_line, option):
    """It was replaced by the JSON (kept only as its .bak)."""
    cal = _calibration(tmp_path, lambda d: None)
    before = cal.read_bytes()
    scenario = tmp_path / "sc.toml"
    scenario.write_text(f"sensor = 'vision'\ncalibration = '{cal}'\nduration_s = 9.0\n")
    assert main(["--scenario", str(scenario), option, str(cal)]) == 2
    one_line(f"{option} {cal} is also an input of this run")
    assert cal.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.toml", "sc.toml"]


@pytest.mark.parametrize("text", ["", " ", "camera-bumped,,led-dead"])
def test_an_empty_faults_list_is_refused_not_a_full_run(one_line, text):
    """--faults '' once chose no mode and started a full single run (issue 27)."""
    assert main(["--faults", text]) == 2
    one_line("--faults", "expected all or comma-separated fault names")
