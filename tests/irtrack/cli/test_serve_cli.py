"""irtrack-serve's bad input: one line naming the problem and the fix, exit status 2; a
signal before it serves: one line, 130 / 143."""

import signal

import pytest

from irtrack.cli.serve import main


@pytest.mark.parametrize("argv, message", [
    ([], "nothing to serve: give --frames DIR --calibration CAL --scene SCENE, or --plant"),
    (["--frames", "d"], "a dataset needs --calibration and --scene too"),
    (["--plant", "--frames", "d"], "--plant simulates its own cameras; drop --frames"),
    (["--plant", "--servo-port", "70000"], "--servo-port 70000: expected a port 0..65535"),
    (["--plant", "--watchdog-s", "0"], "--watchdog-s 0.0: expected > 0 s"),
    (["--frames", "/nonexistent", "--calibration", "c.toml", "--scene", "s.toml"],
     "/nonexistent: no such folder"),
    (["--plant", "--watchdog-s", "inf"], "--watchdog-s inf: expected > 0 s and <= 60 s"),
    (["--plant", "--watchdog-s", "nan"], "--watchdog-s nan"),
    (["--plant", "--duration-s", "inf"], "--duration-s inf: expected a finite number > 0 s"),
    (["--plant", "--duration-s", "-1"], "--duration-s -1.0"),
    (["--plant", "--fps", "nan"], "--fps nan: expected a frame rate > 0"),
    (["--plant", "--fps", "1e9"], "<= 100000 Hz"),
    (["--plant", "--seed", "-1"], "--seed -1: expected an integer >= 0"),
    (["--plant", "--multicast", "1.2.3.4"], "--multicast '1.2.3.4': expected an IPv4 multicast"),
    (["--plant", "--multicast", "bogus"], "--multicast 'bogus'"),
    (["--plant", "--repeat", "--fps", "100", "--body-frame-fit", "triad"],
     "--plant simulates its own cameras; drop --repeat, --fps, --body-frame-fit"),
    (["--plant", "--seed", "0", "--body-frame-fit", "rigid"],
     "--plant simulates its own cameras; drop --body-frame-fit"),
    (["--frames", "d", "--calibration", "c", "--scene", "s", "--servo-port", "1512",
      "--watchdog-s", "1", "--seed", "3"],
     "--servo-port, --watchdog-s, --seed apply to --plant (the simulated wing), not to a"
     " recorded dataset; drop them or serve --plant"),
    (["--frames", "d", "--calibration", "c", "--scene", "s", "--plant-params", "p.toml"],
     "--plant-params applies to --plant"),
    (["--plant", "--address", "bogus.invalid", "--command-port", "0", "--data-port", "0",
      "--servo-port", "0"], "bogus.invalid"),
])
def test_bad_input_is_one_line_and_status_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert err[0].startswith("irtrack-serve: error: ") and message in err[0]


@pytest.mark.parametrize("argv, message", [
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["--plant", "--fps", "abc"], "argument --fps: invalid float value: 'abc'"),
    (["--data-port", "x"], "argument --data-port: invalid int value: 'x'"),
    (["--body-frame-fit", "loose"], "argument --body-frame-fit: invalid choice"),
])
def test_a_usage_error_is_one_line_with_a_help_pointer(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert err[0].startswith("irtrack-serve: error: ")
    assert err[0].endswith("(see irtrack-serve --help)")


@pytest.mark.parametrize("sig, status, word", [
    (signal.SIGTERM, 143, "terminated (SIGTERM)"),
    (signal.SIGINT, 130, "interrupted"),
])
def test_a_signal_before_serving_is_one_line(monkeypatch, capsys, sig, status, word):
    """Stopped while it sets up (the plant built, no socket open yet): one line, the status
    of the signal; once serving, a signal is its normal end (summary, status 0)."""
    import irtrack.closedloop.realtime.hil as hil

    def stopped(*args, **kwargs):
        signal.raise_signal(sig)

    monkeypatch.setattr(hil, "HilPlant", stopped)
    assert main(["--plant", "--quiet"]) == status
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"irtrack-serve: {word} before serving"]


def test_help_lists_both_sources(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "--frames" in out and "--plant" in out and "--multicast" in out


@pytest.mark.parametrize("text", ["[dataset]\nfps = inf\n", "[dataset]\nfps = -5\n",
                                  "[dataset]\nfps = 'fast'\n", "[dataset]\nfps = \n"])
def test_a_bad_dataset_frame_rate_falls_back_to_250_hz(tmp_path, text):
    """irtrack-serve reads dataset.toml as irtrack-track does (it streamed 'at inf Hz')."""
    from irtrack.io.framesource import dataset_fps

    (tmp_path / "dataset.toml").write_text(text)
    assert dataset_fps(tmp_path) is None
    (tmp_path / "dataset.toml").write_text("[dataset]\nfps = 120\n")
    assert dataset_fps(tmp_path) == 120.0
