"""irtrack-run (irtrack.cli.run): one-line errors with exit status 2, options refused where
they cannot apply or honoured, a model run's JSON."""

import json

import numpy as np
import pytest

from irtrack.cli.run import main
from synthetic_data.smartx_rig import default_rig

SHORT = ["--omega", "12", "--duration-s", "7", "--latency-model"]


def test_cli_unknown_controller_one_line_exit_2(capsys):
    assert main(["--controller", "mpc"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--controller 'mpc'" in err[0] and "imndi" in err[0]


def test_cli_plant_typo_exit_2(tmp_path, capsys):
    bad = tmp_path / "p.toml"
    bad.write_text("[backlash]\nwidth = 6\n")
    assert main(["--plant", str(bad), "--controller", "ff"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'width'" in err[0]


def test_cli_single_run_json(tmp_path, capsys):
    out = tmp_path / "one.json"
    assert main(["--controller", "ff", "--omega", "12", "--duration-s", "8", "--sensor", "model",
                 "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    for key in ("rms_mm", "W_b_mm", "L_b_mm"):
        assert np.isfinite(doc[key])
    assert "W_b" in capsys.readouterr().out


def test_calibration_of_another_rig_is_refused(tmp_path, capsys):
    default_rig(4).save(tmp_path / "four.toml")
    assert main([*SHORT, "--calibration", str(tmp_path / "four.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "do not match" in err[0] and "cam4" in err[0]


def test_scenario_typo_and_bad_options_exit_2(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('sensor = "vision"\nomgea_rad_s = 3.0\n')
    assert main(["--scenario", str(path)]) == 2
    assert "omgea_rad_s" in capsys.readouterr().err
    assert main([*SHORT, "--dark-camera", "cam9@1"]) == 2
    assert "cam9" in capsys.readouterr().err
    assert main([*SHORT, "--controller", "mpc"]) == 2


@pytest.mark.parametrize("argv, word", [
    (["--sensor", "model", "--calibration", "c.toml"], "--calibration"),
    (["--sensor", "model", "--dark-camera", "cam0@2"], "--dark-camera"),
    (["--sensor", "model", "--rrd", "x.rrd"], "--rrd"),
    (["--identification", "--duration-s", "-5"], "--duration-s"),
    (["--identification", "--controller", "ff"], "--controller"),
    (["--why-literal", "--plots", "figs"], "--plots"),
    (["--table", "--disturbance", "on"], "--disturbance"),
    (["--table", "--compare-ff"], "--compare-ff"),
    (["--table", "--identification"], "--identification"),
    (["--sensor", "model", "--processes", "2"], "--processes"),
    (["--seeds", "2", "--rrd", "x.rrd"], "--rrd"),
    (["--sensor", "model", "--omega", "1e9"], "--omega"),
    (["--sensor", "model", "--omega", "nan"], "--omega"),
    (["--sensor", "model", "--duration-s", "inf"], "--duration-s"),
    (["--sensor", "model", "--seed", "-1"], "--seed"),
    (["--sensor", "model", "--amplitude-mm", "1000"], "--amplitude-mm"),
    (["--dark-camera", "cam0@-3"], "--dark-camera"),
    (["--dark-camera", "cam0@nan"], "--dark-camera"),
    (["--servo-link", "udp://127.0.0.1:9"], "--servo-link"),
    (["--no-such-option"], "--no-such-option"),
    (["--sensor", "model", "--host-priority", "normal"], "--host-priority"),
    (["--table", "--host-priority", "normal"], "--host-priority"),
    (["--host-priority", "idle"], "--host-priority"),
])
def test_an_option_that_cannot_apply_is_refused_in_one_line(argv, word, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0], err


@pytest.mark.medium
def test_table_honours_omega_controller_and_seeds(tmp_path):
    """--table --omega 9 --controller imndi --seeds 2: FF and IM-NDI at omega 9 only, two
    seeds per cell, the paired improvement, and no 95 % interval (null) from two runs."""
    out = tmp_path / "t.json"
    assert main(["--table", "--sensor", "model", "--omega", "9", "--controller", "imndi",
                 "--seeds", "2", "--duration-s", "8", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    cells = doc["grid"]
    assert {(c["controller"], c["omega"]) for c in cells} == {("ff", 9.0), ("imndi", 9.0)}
    assert all(c["n_seeds"] == 2 and c["rms_mm_ci95"] == [None, None] for c in cells)
    imndi = [c for c in cells if c["controller"] == "imndi"]
    assert all(c["rms_improvement_pct"] > 0 and c["rms_improvement_pct_ci95"] == [None, None]
               for c in imndi)
    assert doc["identification"]["sensor"] == "model"
    assert len(doc["runs"]) == 8


def test_scenario_file_with_options_beside_it(tmp_path):
    """Options given beside --scenario override its values instead of being dropped."""
    path = tmp_path / "s.toml"
    path.write_text('sensor = "model"\ncontroller = "imndi"\nomega_rad_s = 6.0\n')
    out = tmp_path / "r.json"
    assert main(["--scenario", str(path), "--controller", "ff", "--duration-s", "8",
                 "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["controller"] == "ff" and doc["omega"] == 6.0 and doc["sensor"] == "model"


@pytest.mark.slow
def test_host_priority_normal_takes_effect_and_changes_no_figure(tmp_path):
    """--host-priority normal: the span keeps the process's scheduling (latency_priority says
    so); the simulated figures equal the default run's (the scheduling is only timed)."""
    docs = {}
    for prio in ("normal", "realtime"):
        out = tmp_path / f"{prio}.json"
        assert main(["--duration-s", "9", "--host-priority", prio, "--json", str(out)]) == 0
        docs[prio] = json.loads(out.read_text())
    assert docs["normal"]["latency_priority"].startswith("normal")
    for key in ("rms_mm", "W_b_mm", "L_b_mm"):
        assert docs["normal"][key] == docs["realtime"][key]


@pytest.mark.medium
def test_dark_camera_shows_in_the_summary_and_the_json_as_a_fault(tmp_path, capsys):
    """--dark-camera cam0@2: the summary's faults line names it as --fault's are named, with
    the samples held, and the JSON carries it as dark_camera."""
    out = tmp_path / "d.json"
    assert main([*SHORT, "paper", "--calibration", "true", "--dark-camera", "cam0@2",
                 "--json", str(out)]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("faults:")]
    assert lines == [f"faults: cam0 dark from 2 s (--dark-camera);"
                     f" {json.loads(out.read_text())['held_samples']} samples held"]
    assert json.loads(out.read_text())["dark_camera"] == {"camera": "cam0", "from_s": 2.0}


@pytest.mark.medium
def test_seeds_are_named_as_the_json_names_them_and_two_runs_give_no_interval(tmp_path,
                                                                             capsys):
    """--seeds 2 (model sensor): the console says 'seeds 0-1 (n_seeds 2)' as the JSON's seeds
    and n_seeds do, and prints no 95 % interval from 2 runs (the JSON's are null)."""
    out = tmp_path / "s.json"
    assert main(["--sensor", "model", "--seeds", "2", "--duration-s", "9", "--json",
                 str(out)]) == 0
    text = capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["seeds"] == [0, 1] and doc["n_seeds"] == 2
    assert "seeds 0-1 (n_seeds 2)" in text
    assert "95 % interval [" not in text and "no 95 % interval from 2 runs (needs 3)" in text
    assert doc["rms_mm_ci95"] == [None, None]
