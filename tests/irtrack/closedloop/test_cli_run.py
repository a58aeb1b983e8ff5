"""irtrack-run (irtrack.cli.run): one-line errors with exit status 2, a model run's JSON."""

import json

import numpy as np

from irtrack.cli.run import main
from synthetic_data.smartx_rig import default_rig

SHORT = ["--omega", "12", "--duration-s", "7", "--latency-model"]


def test_cli_unknown_controller_one_line_exit_2(capsys):
    assert main(["--controller", "mpc"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown controller 'mpc'" in err[0]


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
