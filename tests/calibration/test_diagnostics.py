"""What a failing or doubtful calibration says: an unsynchronised camera at start-up,
a wand whose middle LED or length disagrees with --wand, sightings bunched in one
corner, bad --model / --noise-px."""

import json

import numpy as np
import pytest
from calib_rigs import ring_rig, wand_recording

from calibration.calibrate import calibrate
from calibration.cli import main
from calibration.demo import make_demo
from calibration.initialise import guess_cameras, initialise
from calibration.report import summarise
from calibration.sightings import Sightings, write_sightings_csv
from irtrack.records.errors import CalibrationError
from irtrack.records.rig import Rig


@pytest.mark.slow
def test_unsynchronised_camera_fails_at_startup_naming_it():
    """Camera cam2's frames shuffled: no pose agrees with its sightings (10-11 % of them
    on the best essential matrix), so the start-up names it, the pairs and what to check."""
    demo = make_demo(n_cameras=3, n_frames=300, seed=1)
    uv = np.array(demo.sightings.uv_px)
    uv[2] = uv[2][np.random.default_rng(0).permutation(300)]
    s = Sightings(demo.sightings.camera_names, uv, np.arange(300), (0, 166, 500))
    with pytest.raises(CalibrationError, match="consistent camera pair for cam2.*synchronised"):
        initialise(s, demo.initial_cameras)


@pytest.mark.medium
def test_wand_middle_led_disagreeing_with_wand_is_flagged():
    """The LEDs sit at 0/110/250 mm, --wand says 0/100/250 (the identification still
    matches at ratio tolerance 0.08). Re-triangulated without the wand constraint the
    middle LED is measured near 110 mm; advice names --wand, the rating is at best fair.
    Measured: 109.95 mm +- 0.008, rated poor."""
    rig = ring_rig(n=4)
    s = wand_recording(rig, 200, 0.03, seed=5, true_offsets_mm=(0.0, 110.0, 250.0))
    result = calibrate(s, guess_cameras(s.camera_names, (1280, 1024), 1100.0))
    summary = summarise(result, s)
    assert summary["wand_middle"]["agrees"] is False
    assert abs(summary["wand_middle"]["measured_mm"] - 110.0) < 2.0
    assert "check --wand" in summary["advice"][0]
    assert summary["rating"] in ("fair", "poor")


@pytest.mark.medium
def test_good_wand_middle_agrees():
    rig = ring_rig(n=3)
    s = wand_recording(rig, 150, 0.03, seed=6)
    summary = summarise(calibrate(s, guess_cameras(s.camera_names, (1280, 1024), 1100.0)), s)
    assert summary["wand_middle"]["agrees"] is True
    assert abs(summary["wand_middle"]["measured_mm"] - 100.0) < 0.05


@pytest.mark.medium
def test_wand_length_disagreeing_with_initial_poses_is_flagged(tmp_path):
    """Sightings of the 500 mm demo wand calibrated with --wand 0,199.2,600 (same ratio, 20 %
    longer) from --initial poses in true mm: the advice says the wand measures ~500 mm."""
    demo = make_demo(n_cameras=3, n_frames=200, seed=2)
    write_sightings_csv(tmp_path / "s.csv", demo.sightings)
    Rig(tuple(demo.initial_cameras)).save(tmp_path / "init.toml")
    js = tmp_path / "s.json"
    assert main(["--detections", str(tmp_path / "s.csv"), "--wand", "0,199.2,600",
                 "--initial", str(tmp_path / "init.toml"), "-o", str(tmp_path / "c.toml"),
                 "--json", str(js), "-q", "--no-progress"]) == 0
    summary = json.loads(js.read_text())
    assert "disagrees with --initial's scale" in summary["advice"][0]
    assert "measures 50" in summary["advice"][0]
    assert summary["rating"] in ("fair", "poor")


@pytest.mark.medium
def test_sightings_bunched_in_one_quadrant_are_reported():
    """Camera cam1 keeps only the sightings in its top-left quadrant: the report gives the
    quadrant fractions and advises more sightings near the image corners for cam1."""
    rig = ring_rig(n=3)
    s = wand_recording(rig, 200, 0.03, seed=8)
    uv = np.array(s.uv_px)
    off = (uv[1, ..., 0] > 640) | (uv[1, ..., 1] > 512)
    uv[1][off] = np.nan
    s = Sightings(s.camera_names, uv, s.frame_ids, s.wand_offsets_mm)
    summary = summarise(calibrate(s, guess_cameras(s.camera_names, (1280, 1024), 1100.0),
                                  ), s)
    q = summary["per_camera"][1]["coverage_quadrants"]
    assert q["top-left"] == 1.0 and q["bottom-right"] == 0.0
    assert any(a.startswith("camera cam1: more sightings near the image corners")
               for a in summary["advice"])


@pytest.mark.parametrize("argv, message", [
    (["--model", "f,k9"], "unknown parameter"),
    (["--model", "f,cx"], "cx and cy are freed together"),
    (["--model", "f,k1", "--fit-k2"], "either --model LIST or"),
    (["--noise-px", "-1"], "must be > 0"),
    (["--target", "t.csv"], "--target needs --detections"),
])
def test_bad_model_options_exit_2_with_one_line(tmp_path, capsys, argv, message):
    code = main(["--demo", "--demo-frames", "60", "--demo-cameras", "3", "-q",
                 "-o", str(tmp_path / "c.toml")] + argv)
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
