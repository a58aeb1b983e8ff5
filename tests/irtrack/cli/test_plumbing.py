"""The console scripts' shared plumbing (irtrack.cli.plumbing): one-line usage errors, one-line
warnings, the exit statuses of a stop, and the line naming a missing extra."""

import signal
import warnings

import pytest

from irtrack.cli.plumbing import (
    OneLineParser,
    Terminated,
    fail,
    needs_extra,
    run_command,
)


def test_usage_error_is_one_line_with_status_2(capsys):
    parser = OneLineParser(prog="irtrack-x")
    parser.add_argument("--n", type=int)
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["--n", "two"])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err == ("irtrack-x: error: argument --n: invalid int value: 'two'"
                   " (see irtrack-x --help)\n")


def test_fail_prints_one_line_and_gives_its_status(capsys):
    assert fail("irtrack-x", "no such file") == 2
    assert fail("irtrack-x", "runs raised", 1, label="") == 1
    assert capsys.readouterr().err == "irtrack-x: error: no such file\nirtrack-x: runs raised\n"


def test_warnings_are_one_line_inside_and_restored_after():
    """The text a warning prints as (warnings.formatwarning) while the command runs."""
    before = warnings.formatwarning
    shown = []

    def body():
        shown.append(warnings.formatwarning("only 40 % of the markers were reconstructed",
                                            UserWarning, "track.py", 170))
        return 0

    assert run_command("irtrack-x", body) == 0
    assert shown == ["irtrack-x: warning: only 40 % of the markers were reconstructed\n"]
    assert warnings.formatwarning is before


@pytest.mark.parametrize("exc, status, word", [
    (KeyboardInterrupt(), 128 + signal.SIGINT, "interrupted"),
    (Terminated(), 128 + signal.SIGTERM, "terminated (SIGTERM)"),
])
def test_a_stop_is_one_line_and_the_signal_status(capsys, exc, status, word):
    def body():
        raise exc

    assert run_command("irtrack-x", body, "; nothing was written") == status
    assert capsys.readouterr().err == f"irtrack-x: {word}; nothing was written\n"


def test_sigterm_inside_the_command_is_an_interrupt(capsys):
    def body():
        signal.raise_signal(signal.SIGTERM)
        return 0

    assert run_command("irtrack-x", body, "") == 128 + signal.SIGTERM
    assert capsys.readouterr().err == "irtrack-x: terminated (SIGTERM)\n"


def test_a_missing_extra_is_named_in_one_line(capsys):
    assert needs_extra("irtrack-x", "campaigns", "json") is None
    assert needs_extra("irtrack-x", "campaigns", "json", "no_such_module_xyz") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no_such_module_xyz" in err
    assert "pip install 'irtrack[campaigns]'" in err
