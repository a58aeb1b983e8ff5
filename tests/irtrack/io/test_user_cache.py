"""Where irtrack keeps its calibrations and recordings (irtrack.io.user_cache): the user's cache
folder or $IRTRACK_CACHE, never the working directory; a calibration made from one folder is
reused from another."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w

from irtrack.cli import run as run_cli
from irtrack.closedloop.sim import self_calibration as sc
from irtrack.io.user_cache import ENV, cache_dir, calibration_dir, recordings_dir, use_cache_dir
from synthetic_data.smartx_rig import default_rig


def test_default_is_the_users_cache_folder_whatever_the_working_directory(
        tmp_path, monkeypatch):
    """No IRTRACK_CACHE: $XDG_CACHE_HOME/irtrack (platformdirs), the same from two working
    directories; calibrations and recordings below it."""
    monkeypatch.delenv(ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    seen = []
    for where in ("a", "b"):
        (tmp_path / where).mkdir()
        monkeypatch.chdir(tmp_path / where)
        seen.append((cache_dir(), calibration_dir(), recordings_dir()))
    assert seen[0] == seen[1]
    assert seen[0] == (tmp_path / "xdg" / "irtrack", tmp_path / "xdg" / "irtrack" / "calibration",
                       tmp_path / "xdg" / "irtrack" / "runs")


def test_irtrack_cache_moves_it_and_reaches_the_processes_started(tmp_path, monkeypatch):
    """IRTRACK_CACHE (relative paths made absolute when set) moves the cache; use_cache_dir
    sets it for this process and a child process sees the same folder."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(ENV, "here")
    assert cache_dir() == tmp_path / "here"
    chosen = use_cache_dir(tmp_path / "moved")
    assert chosen == tmp_path / "moved" == cache_dir()
    child = subprocess.run([sys.executable, "-c", "from irtrack.io.user_cache import cache_dir;"
                            " print(cache_dir())"], capture_output=True, text=True, check=True,
                           cwd=Path(__file__).resolve().parents[3])
    assert child.stdout.strip() == str(tmp_path / "moved")


def test_a_calibration_made_from_one_folder_is_reused_from_another(tmp_path, monkeypatch):
    """A calibration file at the path a run in folder a would make is read (made_s None, not
    made again) by a run started in folder b: the path does not depend on the working
    directory. (The file here is the true rig written where the run looks, so that the test
    does not spend the minute of making one.)"""
    monkeypatch.setenv(ENV, str(tmp_path / "cache"))
    rig = default_rig()
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    monkeypatch.chdir(tmp_path / "a")
    path = sc.calibration_path(rig, 7)
    assert path.parent == tmp_path / "cache" / "calibration"
    path.parent.mkdir(parents=True)
    path.write_bytes(tomli_w.dumps(rig.to_toml_dict()).encode())
    monkeypatch.chdir(tmp_path / "b")
    assert sc.calibration_path(rig, 7) == path
    used, info = sc.own_calibration(rig, 7)
    assert info.path == str(path) and info.made_s is None
    assert used.to_toml_dict() == rig.to_toml_dict()


def test_cache_dir_is_refused_where_it_cannot_take_effect(tmp_path, capsys):
    """--cache-dir with the model sensor (no calibration, no recording) exits 2 in one line;
    a file given as the folder too."""
    assert run_cli.main(["--sensor", "model", "--cache-dir", str(tmp_path)]) == 2
    assert "--cache-dir applies to --sensor vision" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert run_cli.main(["--cache-dir", str(tmp_path / "file"), "--duration-s", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "is not a folder" in err and len(err.splitlines()) == 1


@pytest.fixture(autouse=True)
def _keep_env(monkeypatch):
    """use_cache_dir writes os.environ: restore it after each test."""
    monkeypatch.setenv(ENV, os.environ.get(ENV, ""))
