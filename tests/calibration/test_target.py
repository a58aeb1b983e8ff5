"""Calibration from a surveyed two-plane target (3 cameras, 1920 x 1080), against
OpenCV's calibrateCamera on the same points; planar subsets, --refine-target, the CLI."""

import json

import cv2
import numpy as np
import pytest
from calib_rigs import static_target_sightings, target_rig, two_plane_target

from calibration.calibrate import CalibrationOptions
from calibration.cli import main
from calibration.report import summarise
from calibration.sightings import Sightings
from calibration.target import Target, calibrate_target
from irtrack.records.rig import Rig


def _opencv_mean_error(s: Sightings, c: int, points: np.ndarray) -> float:
    """cv2.calibrateCamera with f (one), principal point, k1, k2 on camera c's mean
    sightings (one view), its mean reprojection error over every sighting [px]."""
    mean = np.nanmean(s.uv_px[c], axis=0)
    seen = np.isfinite(mean).all(1)
    K0 = np.array([[1500.0, 0, 959.5], [0, 1500.0, 539.5], [0, 0, 1]])
    flags = (cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_ASPECT_RATIO
             | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3)
    _, K, d, rv, tv = cv2.calibrateCamera([points[seen].astype(np.float32)],
                                          [mean[seen].astype(np.float32)], (1920, 1080),
                                          K0, np.zeros(5), flags=flags)
    proj = cv2.projectPoints(points[seen], rv[0], tv[0], K, d)[0].reshape(-1, 2)
    e = np.linalg.norm(s.uv_px[c][:, seen] - proj[None], axis=-1)
    return float(np.nanmean(e))


@pytest.fixture(scope="module")
def target_data():
    ids, points = two_plane_target()
    rig = target_rig()
    return rig, Target(ids, points), static_target_sightings(rig, points, 8, 0.05, seed=0)


@pytest.mark.medium
def test_two_plane_target_matches_or_beats_opencv(target_data):
    """Focal length unknown (DLT start), no model flags. Per camera the mean reprojection
    error is no worse than OpenCV's calibrateCamera (f, pp, k1, k2) x 1.05; the truth is
    within 3 reported sigma; the noise floor is the repeatability of the 8 frames.

    Measured: ours 0.0442-0.0448 px vs OpenCV 0.0461-0.0466 px (the lens has small p1,
    p2, which the tests free); focal within 1.3 sigma, principal point within 1.6 sigma;
    noise floor 0.0499-0.0500 px (0.05 injected)."""
    rig, target, s = target_data
    result = calibrate_target(s, target, size_px=(1920, 1080), options=CalibrationOptions())
    summary = summarise(result, s)
    for c, pc in enumerate(summary["per_camera"]):
        assert pc["mean_px"] <= 1.05 * _opencv_mean_error(s, c, target.points_mm)
        truth = rig[c]
        assert abs(pc["focal_px"] - truth.matrix[0, 0]) < 3 * pc["focal_px_std"]
        assert np.all(np.abs(np.array(pc["principal_point_px"]) - truth.matrix[:2, 2])
                      < 3 * np.array(pc["principal_point_px_std"]))
        assert abs(pc["noise_floor_px"] / 0.05 - 1) < 0.1
        assert {"cx", "cy", "k2"} <= set(pc["model"])
    # 8 poses of the target reach 54-58 % of the way to the corners: "great" for that alone
    assert summary["rating"] == "great"
    assert "sightings missing from part of the image in 3 camera(s)" in summary["rating_basis"]
    assert summary["covariance_gauge"] == "the surveyed target"


def test_planar_subset_and_cameras_sharing_nothing(target_data):
    """Camera 0 sees only the plane x = 0 (planar: Zhang's focal start, IPPE pose), camera
    1 only the other plane, in different frames: no sighting is shared, each camera still
    calibrates. One oblique plane pins f only loosely and the principal point not at all.
    Measured: model f, k1, k2 on both, focal errors 20.6 and 0.6 px (1.4 %, 0.04 %), RMS
    1.3-1.5 x the noise floor (the principal point held at the centre)."""
    rig, target, s = target_data
    uv = np.array(s.uv_px[:2])
    left = target.points_mm[:, 0] == 0.0
    uv[0][:, ~left] = np.nan
    uv[1][:, left] = np.nan
    uv[0, 4:] = np.nan
    uv[1, :4] = np.nan
    s2 = Sightings(s.camera_names[:2], uv, s.frame_ids)
    result = calibrate_target(s2, target, size_px=(1920, 1080))
    for c in range(2):
        assert abs(result.cameras[c].matrix[0, 0] / rig[c].matrix[0, 0] - 1) < 0.03
        assert result.residuals[c].excess < 1.6


@pytest.mark.slow
def test_refine_target_absorbs_survey_errors(target_data):
    """The survey is off by 0.3 mm per axis at random: held fixed, the residuals sit well
    above the noise floor; refined (sigma 0.5 mm), they come down to it and the refined
    points are closer to the truth than the survey. Measured: RMS/noise 9.9-10.2 fixed
    (rated poor), 1.003 refined; point error 0.52 -> 0.10 mm RMS."""
    rig, target, s = target_data
    rng = np.random.default_rng(3)
    survey = Target(target.ids, target.points_mm + rng.normal(0, 0.3, target.points_mm.shape))
    fixed = summarise(calibrate_target(s, survey, size_px=(1920, 1080)), s)
    refined_result = calibrate_target(s, survey, size_px=(1920, 1080), refine_target=True,
                                      target_sigma_mm=0.5)
    refined = summarise(refined_result, s)
    worst = max(c["rms_over_noise_floor"] for c in fixed["per_camera"])
    assert worst > 2.0 and fixed["rating"] != "excellent"
    assert max(c["rms_over_noise_floor"] for c in refined["per_camera"]) < 1.25
    points = refined_result.state.points[:, 0]
    # the refined target is in the survey's datum: compare after a rigid fit
    from calibration.demo import similarity

    sc, R, t = similarity(points, target.points_mm)
    aligned = points @ R.T * sc + t

    def rms(a):
        return float(np.sqrt(np.mean(np.sum((a - target.points_mm) ** 2, axis=1))))

    assert rms(aligned) < 0.5 * rms(survey.points_mm)


@pytest.mark.medium
def test_target_cli_writes_the_same_report(tmp_path, target_data):
    """--detections with point ids + --target: JSON per camera with the model, sigmas and
    the target; an unknown point id is one line, exit 2."""
    rig, target, s = target_data
    tpath, dpath = tmp_path / "target.csv", tmp_path / "det.csv"
    tpath.write_text("point,x_mm,y_mm,z_mm\n" + "".join(
        f"{i},{p[0]!r},{p[1]!r},{p[2]!r}\n" for i, p in zip(target.ids, target.points_mm.tolist(),
                                                           strict=True)))
    rows = ["frame,camera,u_px,v_px,point"]
    c, f, p = np.nonzero(s.seen)
    for ci, fi, pi in zip(c, f, p, strict=True):
        u, v = s.uv_px[ci, fi, pi]
        rows.append(f"{fi},{s.camera_names[ci]},{float(u)!r},{float(v)!r},{target.ids[pi]}")
    dpath.write_text("\n".join(rows) + "\n")
    out, js = tmp_path / "cal.toml", tmp_path / "s.json"
    assert main(["--detections", str(dpath), "--target", str(tpath), "--focal-px", "auto",
                 "--image-size", "1920x1080", "-o", str(out), "--json", str(js), "-q"]) == 0
    summary = json.loads(js.read_text())
    assert summary["world_frame"] == "surveyed target" and summary["target"]["points"] == 160
    for key in ("model", "model_reason", "focal_px_std", "principal_point_px_std", "k1_std",
                "center_world_mm_std"):
        assert key in summary["per_camera"][0]
    assert len(Rig.load(out)) == 3
    dpath.write_text("frame,camera,u_px,v_px,point\n0,cam0,1.0,2.0,7\n")
    assert main(["--detections", str(dpath), "--target", str(tpath), "--focal-px", "auto",
                 "--image-size", "1920x1080", "-o", str(out), "-q"]) == 2
