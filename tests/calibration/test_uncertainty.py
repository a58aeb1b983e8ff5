"""Parameter standard deviations against the truth over seeds (coverage), the noise
floor from neighbouring residuals, the structure test, the gauge of the centres."""

import numpy as np
import pytest
from calib_rigs import ring_rig, wand_recording
from scipy import stats

from calibration.calibrate import CalibrationOptions, calibrate
from calibration.demo import similarity
from calibration.initialise import guess_cameras
from calibration.report import summarise
from calibration.residuals import analyse_camera, neighbour_sigma


def _z_scores(seed: int):
    """(f, cx, cy, centre x/y/z) errors over their reported std for one recording."""
    rig = ring_rig(n=5, offset_px=6.0)
    s = wand_recording(rig, 250, noise_px=0.03, seed=seed)
    result = calibrate(s, guess_cameras(s.camera_names, (1280, 1024), 1150.0),
                       CalibrationOptions())
    summary = summarise(result, s)
    z_intr, z_centre = [], []
    ours = np.stack([c.center_world_mm for c in result.cameras])
    true = np.stack([c.center_world_mm for c in rig])
    _, R, _ = similarity(true, ours)  # truth into ours, rigidly (the wand fixes the scale)
    aligned = (true - true.mean(0)) @ R.T + ours.mean(0)
    for c, (cam, truth) in enumerate(zip(result.cameras, rig, strict=True)):
        pc = summary["per_camera"][c]
        z_intr.append((cam.matrix[0, 0] - truth.matrix[0, 0]) / pc["focal_px_std"])
        if pc["principal_point_px_std"] is not None:
            z_intr += list((cam.matrix[:2, 2] - truth.matrix[:2, 2])
                           / np.array(pc["principal_point_px_std"]))
        z_centre += list((ours[c] - aligned[c])
                         / np.sqrt(np.diag(result.uncertainty.center_cov[c])))
    return np.array(z_intr), np.array(z_centre)


@pytest.mark.slow
def test_truth_within_three_sigma_as_often_as_it_should():
    """5 seeds x 5 cameras of a 1280 x 1024 ring (principal points 6-8 px off, k1, k2),
    0.03 px noise, no model flags. Errors over reported std should be N(0, 1): within 3
    sigma ~99.7 % of the time, RMS ~1, and a Kolmogorov-Smirnov test (scipy.stats)
    against N(0, 1) should not reject. A covariance off by x1.5 either way fails the RMS
    bounds (0.75-1.33).

    Measured: intrinsics (f, cx, cy; 75 values) 100 % within 3 sigma (largest 2.3),
    RMS 0.90, KS p 0.56; centres (75 values, rigid-aligned datum) 100 % within 3 sigma
    (largest 2.2), RMS 1.06, KS p 0.72. Where k2 (truth 0.02) is not significant it is
    held at 0, and the covariance carries it as a considered parameter (without: RMS
    1.18 / 1.14, KS p 0.03)."""
    zi, zc = zip(*(_z_scores(seed) for seed in range(5)), strict=True)
    for z in (np.concatenate(zi), np.concatenate(zc)):
        assert np.mean(np.abs(z) < 3.0) >= 0.96
        assert 0.75 < np.sqrt(np.mean(z * z)) < 1.33
        assert stats.kstest(z, "norm").pvalue > 1e-3


@pytest.mark.slow
def test_focal_sigma_is_small_and_the_datum_has_no_net_motion():
    """sigma_f <= 0.5 % of f on a 300-frame ring, and the centre covariance is in the
    aligned datum: the summed centre motions of the gauge (translation) have zero
    variance (1e-9 of a centre's)."""
    rig = ring_rig(n=4)
    s = wand_recording(rig, 300, noise_px=0.03, seed=7)
    result = calibrate(s, guess_cameras(s.camera_names, (1280, 1024), 1100.0))
    summary = summarise(result, s)
    for c in summary["per_camera"]:
        assert 0 < c["focal_px_std"] <= 0.005 * c["focal_px"]
        assert all(v > 0 for v in c["center_world_mm_std"])
    unc = result.uncertainty
    from calibration.covariance import _center_jacobian

    P = 13
    J = np.zeros((3, 4 * P))
    for c in range(4):
        J[:, c * P:(c + 1) * P] = _center_jacobian(result.state, c)
    var_sum = np.diag(J @ unc.cov @ J.T)
    assert np.all(var_sum < 1e-9 * unc.center_cov[:, 0, 0].max() * 16)


def test_noise_floor_ignores_a_smooth_systematic_field():
    """Residuals = 0.02 px per-axis noise + a smooth 0.1 px field (a held principal
    point's kind of error): the neighbour estimate finds the noise within 5 % (measured
    1.2 %), the residual RMS is 5 x that, and both structure tests reject."""
    rng = np.random.default_rng(0)
    uv = rng.uniform([0, 0], [1280, 1024], (3000, 2))
    field = 0.1 * np.stack([np.sin(uv[:, 0] / 400), np.cos(uv[:, 1] / 300)], axis=1)
    r = field + rng.normal(0, 0.02, uv.shape)
    h = np.zeros(len(uv))
    frame = np.arange(len(uv))
    sigma = neighbour_sigma(uv, r, h, frame, 160.0)
    assert abs(sigma / 0.02 - 1) < 0.05
    a = analyse_camera(uv, r, h, frame, (1280, 1024), (640, 512))
    assert a.excess > 3.0
    assert a.position.p_value < 1e-6 and a.radial.p_value < 1e-6
    clean = analyse_camera(uv, rng.normal(0, 0.02, uv.shape), h, frame, (1280, 1024),
                           (640, 512))
    assert abs(clean.excess - 1) < 0.1 and clean.position.p_value > 1e-4


@pytest.mark.medium
def test_intervals_carry_the_parameters_held_by_the_model_selection():
    """12 seeds of a 4-camera 640 x 512 ring (principal points 3-5 px off, k2 0.015), 0.03 px
    noise, the model chosen per camera (k2, p1, p2 mostly held at 0, which the covariance
    carries as considered parameters, calibration.covariance): the centres' and rotations'
    95 % intervals, in the datum of the rigidly aligned centres, contain the truth 90-98 % of
    the time (measured 95.5 % of 288; RMS error/std 0.97) and the a posteriori variance
    factor is 1 within 10 % on Gaussian noise (measured 0.91-1.02)."""
    from calibration.demo import similarity
    from irtrack.records.camera import rodrigues_from_rotation, rotation_from_rodrigues

    rig = ring_rig(n=4, size=(640, 512), focal_px=550.0, dist=(-0.1, 0.015, 0, 0, 0),
                   offset_px=3.0)
    z = []
    for seed in range(12):
        s = wand_recording(rig, 150, noise_px=0.03, seed=seed, offsets_mm=(0.0, 100.0, 250.0))
        result = calibrate(s, guess_cameras(s.camera_names, (640, 512), 550.0))
        unc = result.uncertainty
        assert abs(unc.variance_factor - 1.0) < 0.1
        ours = np.stack([c.center_world_mm for c in result.cameras])
        true = np.stack([c.center_world_mm for c in rig])
        _, R, _ = similarity(true, ours)
        aligned = (true - true.mean(0)) @ R.T + ours.mean(0)
        for c, (cam, truth) in enumerate(zip(result.cameras, rig, strict=True)):
            z += list((ours[c] - aligned[c]) / np.sqrt(np.diag(unc.center_cov[c])))
            turn = rotation_from_rodrigues(cam.rvec) @ (rotation_from_rodrigues(truth.rvec)
                                                         @ R.T).T
            z += list(np.rad2deg(rodrigues_from_rotation(turn).reshape(3))
                      / unc.rotation_std_deg(c))
    z = np.abs(np.array(z))
    assert 0.90 <= np.mean(z < 1.959964) <= 0.98
    assert 0.8 < np.sqrt(np.mean(z * z)) < 1.25
