"""irtrack-track under hostile input: every bad option, frame folder or output is exit 2
with one line on stderr and nothing written; Ctrl-C and SIGTERM leave the old outputs and
no temporary."""

import shutil
import signal

import cv2
import numpy as np
import pytest

from irtrack.cli.track import main
from irtrack.io.recording import Recorder
from synthetic_data.cli import main as synth_main


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """3 cameras, 2 frames, 1024 x 1024."""
    out = tmp_path_factory.mktemp("bad") / "d"
    assert synth_main(["--out", str(out), "--frames", "2", "--seed", "4", "--cameras", "3",
                       "--resolution", "1024x1024", "--quiet"]) in (0, None)
    return out


def _copy(dataset, tmp_path):
    dst = tmp_path / "dd"
    shutil.copytree(dataset, dst)
    return dst


def _track(frames, out_dir, *extra):
    return main(["--frames", str(frames), "--calibration", str(frames / "calibration.toml"),
                 "--scene", str(frames / "scene.toml"), "--out", str(out_dir / "m.csv"),
                 "--quiet", *extra])


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "1e308"])
def test_bad_fps_is_refused(dataset, tmp_path, one_line, value):
    assert _track(dataset, tmp_path, "--fps", value) == 2
    one_line("--fps", "e.g. --fps 250")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv, words", [
    (["--frames", "d", "--bogus"], ["unrecognized arguments: --bogus", "--help"]),
    (["--frames", "d", "--fps", "abc"], ["invalid float value", "--help"]),
    ([], ["--frames", "--help"]),
    (["--frames", "d", "--baseline-frames", "-5:-1"], ["--baseline-frames", "--help"]),
    (["--frames", "d"], ["nothing to do", "--help"]),
])
def test_usage_errors_are_one_line_with_a_pointer_to_help(one_line, argv, words):
    assert main(argv) == 2
    one_line(*words)


def _png(path, shape, dtype):
    path.unlink()
    cv2.imwrite(str(path), np.full(shape, 10, dtype))


@pytest.mark.parametrize("what, edit, words", [
    ("a smaller frame", lambda d: _png(d / "cam1" / "000001.png", (512, 512), np.uint8),
     ["000001.png is 512 x 512 px, 8-bit", "000000.png", "one image size and bit depth"]),
    ("a 16-bit frame", lambda d: _png(d / "cam1" / "000001.png", (1024, 1024), np.uint16),
     ["1024 x 1024 px, 16-bit", "8-bit", "move the odd frames"]),
    ("a camera smaller than calibrated", lambda d: [
        _png(p, (512, 512), np.uint8) for p in sorted((d / "cam2").glob("*.png"))],
     ["frames of cam2", "512 x 512 px", "1024 x 1024 px", "calibration"]),
])
def test_frame_folders_that_do_not_fit_are_refused(dataset, tmp_path, one_line, what, edit,
                                                    words):
    frames = _copy(dataset, tmp_path)
    edit(frames)
    out = tmp_path / "out"
    out.mkdir()
    assert _track(frames, out) == 2
    one_line(*words)
    assert not list(out.iterdir())


def test_mixed_frames_are_refused_in_detection_only_mode_too(dataset, tmp_path, one_line):
    frames = _copy(dataset, tmp_path)
    _png(frames / "cam0" / "000001.png", (512, 512), np.uint8)
    assert main(["--frames", str(frames), "--detections-out", str(tmp_path / "b.csv")]) == 2
    one_line("one image size and bit depth")
    assert not (tmp_path / "b.csv").exists()


@pytest.mark.parametrize("option", ["--out", "--wing", "--json", "--c3d"])
def test_an_output_in_a_read_only_folder_is_one_line(dataset, tmp_path, one_line, readonly_dir,
                                                      option):
    argv = ["--frames", str(dataset), "--calibration", str(dataset / "calibration.toml"),
            "--scene", str(dataset / "scene.toml"), option, str(readonly_dir / "x"), "--quiet"]
    assert main(argv) == 2
    one_line(str(readonly_dir))
    assert not list(readonly_dir.iterdir())


def _interrupt_at(monkeypatch, target, name, signum):
    original = getattr(target, name)
    calls = []

    def hit(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            signal.raise_signal(signum)  # to this thread: handled at once
            for _ in range(1000):  # the handler runs between bytecodes
                pass
        return original(*args, **kwargs)

    monkeypatch.setattr(target, name, hit)


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.medium
def test_ctrl_c_or_sigterm_while_recording_keeps_old_outputs_and_no_temporary(
        dataset, tmp_path, one_line, monkeypatch, signum, status):
    """The signal arrives while the .rrd is being written, after the CSV and JSON were
    staged: nothing is replaced, the staged files and the recording's temporary go."""
    for name in ("m.csv", "s.json"):
        (tmp_path / name).write_text("precious")
    before = signal.getsignal(signal.SIGTERM)
    _interrupt_at(monkeypatch, Recorder, "log_markers", signum)
    rc = _track(dataset, tmp_path, "--json", str(tmp_path / "s.json"), "--rrd",
                str(tmp_path / "t.rrd"))
    assert rc == status
    one_line("nothing was written")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "s.json"]
    assert all((tmp_path / n).read_text() == "precious" for n in ("m.csv", "s.json"))
    assert signal.getsignal(signal.SIGTERM) is before
