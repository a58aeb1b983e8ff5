"""Per-camera model selection and the rating against the noise floor, on rigs unlike
the default: the issue's 7-camera ring (1280 x 1024, f 1100 px, principal points
5-7 px off centre, k1 -0.12, k2 0.02, wand 0/100/250 mm) and a narrow field of view."""

import numpy as np
import pytest
from calib_rigs import ring_rig, wand_recording

from calibration.calibrate import CalibrationOptions, calibrate
from calibration.demo import compare_with_truth
from calibration.initialise import guess_cameras
from calibration.report import summarise


def _rigid_rms_mm(cameras, truth) -> float:
    a = np.stack([c.center_world_mm for c in cameras])
    b = np.stack([c.center_world_mm for c in truth])
    A, B = a - a.mean(0), b - b.mean(0)
    U, _, Vt = np.linalg.svd(B.T @ A)
    R = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    return float(np.sqrt(np.mean(np.sum((A @ R.T - B) ** 2, axis=1))))


@pytest.fixture(scope="module")
def ring():
    rig = ring_rig()
    s = wand_recording(rig, 300, noise_px=0.022, seed=2)
    initial = guess_cameras(s.camera_names, (1280, 1024), 1150.0)
    return rig, s, initial


@pytest.mark.slow
def test_default_model_frees_the_principal_point_on_a_wide_ring(ring):
    """No model flags: every camera frees its principal point (and k2 where it shows),
    the camera centres land within 2 mm RMS, rotations 0.05 deg, focal 0.5 %.

    Measured: model f, cx, cy, k1, k2 on 7/7 cameras (principal point chi2 10800-39000
    on 2 dof), centres 0.05 mm RMS, rotations 0.0054 deg, focal 0.0065 %; the RMS at
    0.98-1.04 x the noise floor, but two cameras' sightings reach 56 % of the way to the
    corners (the others 60-67 %), so the rating is "great", not "excellent"."""
    rig, s, initial = ring
    result = calibrate(s, initial, CalibrationOptions())
    assert all({"cx", "cy"} <= set(result.model(c)) for c in range(len(rig)))
    errors = compare_with_truth(result.cameras, rig)
    assert _rigid_rms_mm(result.cameras, rig) < 2.0
    assert errors["rotation_error_deg_max"] < 0.05
    assert errors["focal_error_pct_max"] < 0.5
    summary = summarise(result, s)
    assert summary["rating"] == "great"
    assert "sightings missing from part of the image in 2 camera(s)" in summary["rating_basis"]
    reasons = summary["per_camera"][0]["model_reason"]
    assert any(r.startswith("cx, cy freed: chi2") for r in reasons)


@pytest.mark.slow
def test_fixed_principal_point_is_not_rated_excellent_and_advice_says_free_it(ring):
    """The issue's trap: f + k1 with the principal point held at the image centre fits
    to ~2.5 x the noise and puts the centres millimetres off. The rating must not say
    excellent, and the advice must name the fix.

    Measured: centres 3.1 mm RMS, rotations 0.41 deg, focal 0.32 %; RMS 2.1-3.6 x the
    noise floor; rating fair; advice 'free the principal point' for 7/7 cameras."""
    rig, s, initial = ring
    result = calibrate(s, initial, CalibrationOptions(model=("f", "k1")))
    assert _rigid_rms_mm(result.cameras, rig) > 1.0  # the trap is real
    summary = summarise(result, s)
    assert summary["rating"] not in ("excellent", "great")
    assert max(c["rms_over_noise_floor"] for c in summary["per_camera"]) > 1.6
    assert sum("free the principal point" in a for a in summary["advice"]) >= 5
    assert all(c["model"] == ["f", "k1"] for c in summary["per_camera"])


@pytest.mark.slow
def test_narrow_field_of_view_does_not_free_what_it_cannot_pin():
    """12 deg field of view (f 6000 px at 1280 x 1024, 7 m away): a principal point
    trades against the rotation, its std would be ~1 px (limit 0.82 px), so it stays
    fixed although its 6-8 px offset is 'significant'; p1, p2 (which would stand in
    for it) and k2 stay fixed too.

    Measured: model f, k1 on 4/4 cameras, principal point std if freed 0.94-1.29 px."""
    rig = ring_rig(n=4, focal_px=6000.0, distance_mm=7000.0, offset_px=6.0)
    s = wand_recording(rig, 400, noise_px=0.03, seed=1)
    result = calibrate(s, guess_cameras(s.camera_names, (1280, 1024), 6300.0))
    for c in range(4):
        assert result.model(c) == ("f", "k1")
        pp = result.decisions[c][("cx", "cy")]
        assert not pp.freed and pp.std_px > pp.limit_px
    summary = summarise(result, s)
    assert summary["per_camera"][0]["principal_point_px_std"] is None
    assert summary["per_camera"][0]["focal_px_std"] > 0


@pytest.mark.medium
def test_model_flag_forces_the_model():
    """--model f,k1,cx,cy,k2 (the options' model) is used as given on every camera."""
    rig = ring_rig(n=3)
    s = wand_recording(rig, 120, noise_px=0.03, seed=4)
    result = calibrate(s, guess_cameras(s.camera_names, (1280, 1024), 1100.0),
                       CalibrationOptions(model=("f", "cx", "cy", "k1", "k2")))
    assert all(result.model(c) == ("f", "cx", "cy", "k1", "k2") for c in range(3))
    assert "by the options" in result.decisions[0][("k2",)].reason()
