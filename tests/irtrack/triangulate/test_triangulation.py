"""n-view triangulation on the default rig: projected truth + seeded pixel noise."""

import numpy as np
import pytest

from irtrack.records.errors import ShapeError
from irtrack.records.rig import RigArrays
from irtrack.triangulate.triangulation import METHODS, dlt_linear, dlt_svd, refine, triangulate
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import default_layout, marker_positions_world


@pytest.fixture(scope="module")
def scene():
    rig = default_rig()
    arrays = RigArrays.from_rig(rig)
    X = marker_positions_world(default_layout(), np.linspace(-5, 5, 12))
    return rig, arrays, X


def test_rig_arrays_project_equals_camera_project(scene):
    rig, ra, X = scene
    assert np.abs(ra.project(X) - rig.project(X)).max() < 1e-9


def test_undistort_round_trip_matches_camera(scene):
    rig, ra, X = scene
    px = ra.project(X)
    nrm = ra.undistort(px)
    for k, cam in enumerate(rig):
        assert np.abs(nrm[k] - cam.undistort_pixels(px[k])).max() < 1e-13
        assert np.abs(nrm[k] - cam.project_undistorted(X)).max() < 1e-12


@pytest.mark.parametrize("method", METHODS)
def test_noise_free_recovers_truth(scene, method):
    _, ra, X = scene
    tri = triangulate(ra, ra.undistort(ra.project(X)), method=method)
    assert np.abs(tri.points_world_mm - X).max() < 1e-6
    assert np.all(tri.n_views == 5) and np.nanmax(tri.reproj_px) < 1e-6


def test_dlt_agrees_with_aniposelib(scene):
    """Pure linear DLT vs aniposelib's triangulate_simple on the same undistorted
    observations: measured max difference 0 to ~1e-9 mm (identical system and SVD)."""
    cameras = pytest.importorskip("aniposelib.cameras")
    _, ra, X = scene
    rng = np.random.default_rng(3)
    nrm = ra.undistort(ra.project(X) + rng.normal(0, 0.1, (5, len(X), 2)))
    nrm[1, 4] = np.nan  # a view missing: both must drop its rows
    ours = dlt_svd(nrm, ra.extrinsics)
    mats = np.concatenate([ra.extrinsics, np.tile([0, 0, 0, 1.0], (5, 1, 1))], axis=1)
    # the numba function's own Python source (py_func): same code, no 30 s JIT compile
    simple = getattr(cameras.triangulate_simple, "py_func", cameras.triangulate_simple)
    theirs = np.array([simple(nrm[np.isfinite(nrm[:, j, 0]), j],
                              mats[np.isfinite(nrm[:, j, 0])]) for j in range(len(X))])
    assert np.abs(ours - theirs).max() < 1e-6


def test_linear_normal_equations_close_to_svd(scene):
    """Inhomogeneous vs homogeneous DLT differ by the algebraic normalisation only:
    measured ~4e-5 mm at 0.05 px noise."""
    _, ra, X = scene
    rng = np.random.default_rng(4)
    nrm = ra.undistort(ra.project(X) + rng.normal(0, 0.05, (5, len(X), 2)))
    seen = np.ones(nrm.shape[:2], bool)
    assert np.abs(dlt_linear(nrm, ra.extrinsics, seen) - dlt_svd(nrm, ra.extrinsics)).max() < 1e-3


def test_noisy_accuracy_and_refinement(scene):
    """0.05 px noise, 40 seeded trials: RMS 3-D error measured 0.0503 mm (linear),
    0.0498 mm (reweighted, = Gauss-Newton to 1e-5 mm). A wrong DLT row or weight
    gives errors of millimetres."""
    _, ra, X = scene
    rng = np.random.default_rng(0)
    err = {m: [] for m in METHODS}
    for _ in range(40):
        nrm = ra.undistort(ra.project(X) + rng.normal(0, 0.05, (5, len(X), 2)))
        for m in METHODS:
            err[m].append(triangulate(ra, nrm, method=m).points_world_mm - X)
    rms = {m: float(np.sqrt(np.mean(np.sum(np.square(err[m]), axis=-1)))) for m in METHODS}
    assert rms["linear"] < 0.06
    assert rms["reweighted"] <= rms["linear"] + 1e-4
    a = np.array(err["reweighted"])
    b = np.array(err["gauss-newton"])
    assert np.abs(a - b).max() < 1e-3


def test_gauss_newton_converges_from_a_bad_start(scene):
    _, ra, X = scene
    nrm = ra.undistort(ra.project(X))
    seen = np.ones(nrm.shape[:2], bool)
    start = X + 5.0
    out = refine(start, nrm, ra.extrinsics, seen, ra.focal_px, iterations=6)
    assert np.abs(out - X).max() < 1e-6


def test_bad_view_rejected(scene):
    """A view 20 px off is dropped (the others stay); error back to the noise level."""
    _, ra, X = scene
    rng = np.random.default_rng(5)
    px = ra.project(X) + rng.normal(0, 0.05, (5, len(X), 2))
    px[2, 5] += 20.0
    px[0, 9] -= 15.0
    tri = triangulate(ra, ra.undistort(px))
    assert tri.used[:, 5].tolist() == [True, True, False, True, True]
    assert tri.used[:, 9].tolist() == [False, True, True, True, True]
    assert np.linalg.norm(tri.points_world_mm[5] - X[5]) < 0.2
    assert tri.n_views[5] == 4 and tri.reproj_px[5] < 0.2
    # without rejection the bad view pulls the point by millimetres
    loose = triangulate(ra, ra.undistort(px), max_view_error_px=np.inf)
    assert np.linalg.norm(loose.points_world_mm[5] - X[5]) > 1.0


def test_fewer_than_two_views_is_nan(scene):
    _, ra, X = scene
    nrm = ra.undistort(ra.project(X))
    nrm[1:, 3] = np.nan
    nrm[2:, 4] = np.nan
    tri = triangulate(ra, nrm)
    assert np.all(np.isnan(tri.points_world_mm[3])) and tri.n_views[3] == 1
    assert np.isnan(tri.reproj_px[3]) and not tri.used[:, 3].any()
    assert np.abs(tri.points_world_mm[4] - X[4]).max() < 1e-6 and tri.n_views[4] == 2
    assert np.all(np.isnan(dlt_svd(nrm, ra.extrinsics)[3]))


def test_shape_checked(scene):
    _, ra, _ = scene
    with pytest.raises(ShapeError, match=r"expected shape \(5, n_points, 2\)"):
        triangulate(ra, np.zeros((4, 3, 2)))
