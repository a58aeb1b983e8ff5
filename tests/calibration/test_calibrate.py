"""End-to-end calibration against ground truth: the default rig by wand, the
752 x 480 single-LED rig with unknown intrinsics and outliers, and the start-up."""

import json

import numpy as np
import pytest
from calib_rigs import single_led, small_rig

from calibration.calibrate import CalibrationOptions, calibrate
from calibration.cli import main
from calibration.demo import compare_with_truth, make_demo
from calibration.initialise import check_connected, initialise
from calibration.report import summarise
from calibration.sightings import Sightings, write_sightings_csv
from irtrack.records.errors import CalibrationError
from irtrack.records.rig import Rig
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wand import wand_frames


@pytest.mark.medium
def test_wand_calibration_recovers_the_default_rig():
    """600 wand frames, 0.03 px noise, focal 10 % off, poses perturbed, pp and k1, k2 free.

    Measured: centres 0.016 mm, rotations 0.003 deg, focal 0.002 %, mean 3-D wand
    error 0.012 mm, reprojection RMS 0.027 px vs 0.03 injected. Tolerances are the
    issue's (1 mm, 0.02 deg, 0.2 %, 0.1 mm, RMS within 20 %). The demo's wand stays in part
    of each view (reach 30-57 % of the half diagonal, an empty quadrant in two cameras), so
    the rating is "good", not "excellent", and says why."""
    demo = make_demo(n_frames=600, seed=3)
    result = calibrate(demo.sightings, demo.initial_cameras,
                       CalibrationOptions(fit_principal_point=True, fit_k2=True))
    errors = compare_with_truth(result.cameras, demo.truth)
    summary = summarise(result, demo.sightings)
    assert errors["camera_center_error_mm_max"] < 1.0
    assert errors["rotation_error_deg_max"] < 0.02
    assert errors["focal_error_pct_max"] < 0.2
    assert summary["mean_3d_error_mm"] < 0.1
    assert abs(summary["reprojection_rms_px"] / 0.03 - 1.0) < 0.2
    assert summary["outliers_rejected"] == 0
    assert abs(summary["wand_length_mean_mm"] - 500.0) < 0.05
    assert summary["rating"] == "good"
    assert "sightings missing from part of the image in 5 camera(s)" in summary["rating_basis"]


def test_startup_uses_each_cameras_own_intrinsics():
    """One camera with a 0.6x focal length (a wider lens): start-up rotations within
    0.05 deg of the truth (measured 0.01); giving every camera camera 0's
    intrinsics, as a known peer bug did, is off by degrees (measured > 2 deg)."""
    truth = default_rig()
    cams = list(truth)
    K = cams[2].matrix.copy()
    K[0, 0] *= 0.6
    K[1, 1] *= 0.6
    cams[2] = cams[2].with_intrinsics(matrix=K)
    truth = Rig(tuple(cams))
    w = wand_frames(400, np.random.default_rng(1))
    uv = truth.project(w)
    s = Sightings(tuple(truth.names), uv, np.arange(400), (0, 166, 500))

    def rotation_errors(initial):
        state, root = initialise(s, initial)
        R0 = truth[root].R_camera_from_world
        out = []
        for c, cam in enumerate(truth):
            R_true = cam.R_camera_from_world @ R0.T  # relative to the root camera
            d = state.R[c] @ state.R[root].T @ R_true.T
            out.append(np.rad2deg(np.arccos(np.clip((np.trace(d) - 1) / 2, -1, 1))))
        return max(out)

    assert rotation_errors(list(truth)) < 0.05
    same = [c.with_intrinsics(matrix=truth[0].matrix, dist=truth[0].dist) for c in truth]
    assert rotation_errors(same) > 1.0


def test_disconnected_cameras_are_named_with_counts():
    uv = np.full((4, 200, 1, 2), np.nan)
    uv[[0, 1], :100] = 100.0
    uv[[2, 3], 100:] = 200.0
    uv[1, 150] = 50.0  # one shared sighting between the groups
    s = Sightings(("a", "b", "c", "d"), uv, np.arange(200))
    with pytest.raises(CalibrationError) as info:
        check_connected(s, 30)
    text = str(info.value)
    assert "not connected" in text
    assert "{a (100 sightings), b (101 sightings)}" in text
    assert "{c (100 sightings), d (100 sightings)}" in text
    assert "shares 1" in text


@pytest.mark.medium
def test_single_led_small_rig_unknown_intrinsics(tmp_path):
    """4 cameras at 752 x 480, one LED, no wand, 5 % of sightings replaced by random
    pixels, only --image-size and --focal-px auto given.

    Measured: mean reprojection 0.15 px over inliers (17.9 px over all sightings),
    393 sightings rejected for 324 corrupted (the extra are partners of a corrupted
    view in two-view points), focal lengths within 0.3 %, centres within 5.1 mm of a
    ~4000 x 3000 mm rig after similarity alignment, rotations 0.46 deg (see below)."""
    truth = small_rig()
    s, corrupt = single_led(truth, 2000, noise_px=0.2, outlier_fraction=0.05, seed=0)
    csv_path = tmp_path / "led.csv"
    write_sightings_csv(csv_path, s)
    out, js = tmp_path / "cal.toml", tmp_path / "s.json"
    code = main(["--detections", str(csv_path), "--no-wand", "--image-size", "752x480",
                 "--focal-px", "auto", "-o", str(out), "--json", str(js), "-q",
                 "--no-progress"])
    assert code == 0
    summary = json.loads(js.read_text())
    assert summary["reprojection_mean_px"] < 1.0
    assert summary["reprojection_mean_px"] < 0.3
    assert summary["reprojection_mean_all_px"] > 5 * summary["reprojection_mean_px"]
    n_corrupt = int(corrupt.sum())
    assert n_corrupt <= summary["outliers_rejected"] <= 1.5 * n_corrupt
    assert sum(c["outliers"] for c in summary["per_camera"]) == summary["outliers_rejected"]
    rig = Rig.load(out)
    errors = compare_with_truth(list(rig), truth)
    assert errors["focal_error_pct_max"] < 2.0
    assert errors["camera_center_error_mm_max"] < 10.0  # rig ~4000 x 3000 mm
    # the principal point stays at the image centre (SPEC.md section 6); the truth's
    # is up to 6 px off, i.e. up to 0.42 deg of rotation at f = 820 px
    assert errors["rotation_error_deg_max"] < 0.6


@pytest.mark.medium
def test_single_led_from_initial_poses_keeps_their_units():
    """No wand, --initial poses in mm (truth, focal 3 % off): the result stays in the
    initial rig's frame and units. Measured: centres within 1.6 mm without any
    alignment, focal within 0.04 %."""
    truth = small_rig()
    s, _ = single_led(truth, 800, noise_px=0.2, outlier_fraction=0.0, seed=4)
    initial = []
    for cam in truth:
        K = cam.matrix.copy()
        K[0, 0] *= 1.03
        K[1, 1] *= 1.03
        initial.append(cam.with_intrinsics(matrix=K, dist=np.zeros(5)))
    result = calibrate(s, initial, CalibrationOptions(use_initial_poses="yes"))
    assert result.start == "initial poses"
    errors = compare_with_truth(result.cameras, truth)
    assert errors["world_center_error_mm_max"] < 10.0
    assert errors["focal_error_pct_max"] < 1.0
