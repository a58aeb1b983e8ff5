"""irtrack-serve's bad input: one line naming the problem and the fix, exit status 2."""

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
])
def test_bad_input_is_one_line_and_status_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("irtrack-serve: error: ") and message in err[-1]


def test_help_lists_both_sources(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--frames" in out and "--plant" in out and "--multicast" in out
