"""irtrack-sweep's command line: --help, --list, and bad input as one line with exit 2."""

import pytest

from irtrack.cli.sweep import main


def test_help_and_list(capsys):
    assert main(["--help"]) == 0
    assert "--scheduler" in capsys.readouterr().out
    assert main(["--list"]) == 0
    out = capsys.readouterr().out
    assert "smoke: 32 runs" in out and "robustness: 2000 runs" in out


@pytest.mark.parametrize("argv, match", [
    ([], "give a CAMPAIGN"),
    (["smoke"], "give --out"),
    (["smok", "--out", "{tmp}/r.parquet"], "neither a built-in"),
    (["smoke", "--out", "{tmp}/r.parquet", "--workers", "0"], "--workers 0"),
    (["smoke", "--out", "{tmp}/r.parquet", "--workers", "2", "--scheduler", "tcp://x:1"],
     "drop one of them"),
    (["smoke", "--out", "{tmp}/r.parquet", "--verify", "2"], "--verify applies to --report"),
    (["smoke", "--out", "{tmp}/r.parquet", "--scheduler", "tcp://x:1", "--dashboard", ":0"],
     "--dashboard places the local cluster"),
    (["smoke", "--out", "{tmp}"], "is a folder"),
    (["{tmp}/bad.toml", "--out", "{tmp}/r.parquet"], r"\[axes\] unknown axis 'omegas'"),
    (["--report", "{tmp}/missing.parquet"], "does not exist"),
    (["--report", "{tmp}/bad.toml"], "not a readable Parquet file"),
    (["--report", "{tmp}/r.parquet", "--out", "{tmp}/x.parquet"], "give it alone"),
])
def test_bad_input_is_one_line_and_status_2(argv, match, tmp_path, capsys):
    (tmp_path / "bad.toml").write_text('name = "b"\n[axes]\ncontroller = ["ff"]\n'
                                       'omega_rad_s = [3.0]\nomegas = [3.0]\n')
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("irtrack-sweep:")
    assert __import__("re").search(match, err), err
