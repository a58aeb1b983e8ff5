"""The tracker's compiled geometry (irtrack.track_kernels) against its numpy twins:
undistortion (cv2), projection, the prediction claims and the reweighted triangulation
with bad-view rejection, on the default rig with seeded noise, outliers and gaps."""

import cv2
import numpy as np
import pytest

from irtrack.correspond import match_predictions, stack_observations
from irtrack.track_kernels import (
    UNDISTORT_ITERATIONS,
    claim_nearest,
    project_pixels,
    track_markers,
    triangulate_start,
    undistort_pixels,
)
from irtrack.triangulation import RigArrays, triangulate
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import default_layout, marker_positions_world


@pytest.fixture(scope="module")
def scene():
    rig = default_rig()
    ra = RigArrays.from_rig(rig)
    X = marker_positions_world(default_layout(), np.linspace(-5, 5, 12))
    return ra, X, ra.dist_rows, rig


def test_undistort_equals_cv2(scene):
    """27 x 5 noisy pixels, a camera with fewer: equal to cv2.undistortPoints with 10
    fixed-point steps bit for bit (the same operations), NaN beyond the counts."""
    ra, X, dist, _ = scene
    rng = np.random.default_rng(1)
    px = ra.project(X) + rng.normal(0, 0.5, (5, len(X), 2))
    counts = np.array([27, 27, 20, 27, 0])
    out = np.empty_like(px)
    undistort_pixels(ra.matrix, dist, px, counts, UNDISTORT_ITERATIONS, out)
    for c, n in enumerate(counts):
        want = cv2.undistortPoints(px[c, :n].reshape(-1, 1, 2), ra.matrix[c], dist[c],
                                   criteria=(cv2.TERM_CRITERIA_COUNT, UNDISTORT_ITERATIONS,
                                             0.0)).reshape(-1, 2) if n else np.zeros((0, 2))
        np.testing.assert_array_equal(out[c, :n], want)
        assert np.isnan(out[c, n:]).all()


def test_project_equals_camera_project(scene):
    """Projection of the wing, a NaN point and one behind the cameras: equal to
    Camera.project (camera.project_camera_points) to <= 1e-9 px (measured 2e-13: the
    camera transform summed in another order), NaN where it is."""
    ra, X, dist, rig = scene
    pts = np.vstack([X, [np.nan] * 3, [0.0, 0.0, -5000.0]])  # the cameras look up
    out = np.empty((5, len(pts), 2))
    project_pixels(ra.extrinsics, ra.matrix, dist, pts, out)
    np.testing.assert_allclose(out[:, :-2], rig.project(X), rtol=0, atol=1e-9)
    assert np.isnan(out[:, -2:]).all()


def test_claims_equal_match_predictions(scene):
    """Shuffled noisy observations plus ghosts; predictions 0.3 mm off, one NaN, one far,
    one duplicated (two claims on one observation: counted): nearest index and claims
    equal match_predictions' wherever no observation is claimed twice."""
    ra, X, _, _ = scene
    rng = np.random.default_rng(2)
    px = ra.project(X) + rng.normal(0, 0.05, (5, len(X), 2))
    obs = []
    for c in range(5):
        p = np.concatenate([px[c, rng.permutation(len(X))], rng.uniform(50, 2000, (4, 2))])
        obs.append(ra.undistort_camera(c, p))
    obs = stack_observations(obs)
    pred = np.vstack([X + rng.normal(0, 0.3, X.shape), [np.nan] * 3, X[0] + 500.0, X[3]])
    gate = np.full(len(pred), 3.0)
    nearest = np.empty((5, len(pred)), np.int64)
    ok = np.empty((5, len(pred)), bool)
    claims = np.empty(obs.shape[:2], np.int64)
    claim_nearest(ra.extrinsics, ra.focal_px, obs, pred, gate, nearest, ok, claims)
    want = match_predictions(ra, obs, pred, gate)
    single = claims[np.arange(5)[:, None], nearest] <= 1
    np.testing.assert_array_equal(ok[single], want.matched[single])
    np.testing.assert_array_equal(nearest[ok & single], want.index[ok & single])
    assert (claims > 1).any(axis=1).all()  # marker 3 and its duplicate, in every camera
    assert not ok[:, -3:-1].any()


@pytest.mark.parametrize("iterations", [1, 2])
def test_triangulation_equals_numpy_triangulate(scene, iterations):
    """0.1 px noise, a 6 px outlier view (rejected), points seen twice, once (NaN) and
    never, a start 0.2 mm off, one NaN start: equal to triangulate(..., start_world_mm)
    to <= 1e-9 mm and px (measured ~1e-12: normal equations summed in another order), the
    same views used and counts."""
    ra, X, _, _ = scene
    rng = np.random.default_rng(3)
    px = ra.project(X) + rng.normal(0, 0.1, (5, len(X), 2))
    px[2, 4] += 6.0
    nrm = ra.undistort(px)
    nrm[:3, 7] = np.nan
    nrm[:4, 8] = np.nan
    nrm[:, 9] = np.nan
    start = X + rng.normal(0, 0.2, X.shape)
    start[11] = np.nan
    want = triangulate(ra, nrm, iterations=iterations, max_view_error_px=1.4,
                       start_world_mm=start)
    m = len(X)
    points, rms, n_views = np.empty((m, 3)), np.empty(m), np.empty(m, np.int64)
    used, err = np.empty((5, m), bool), np.empty((5, m))
    triangulate_start(ra.extrinsics, ra.focal_px, nrm, start, iterations, 1.4, 2, points,
                      rms, n_views, used, err, np.zeros(5))
    np.testing.assert_allclose(points, want.points_world_mm, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rms, want.reproj_px, rtol=0, atol=1e-9)
    np.testing.assert_allclose(err, want.view_error_px, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(n_views, want.n_views)
    np.testing.assert_array_equal(used, want.used)
    assert not used[2, 4] and used[:, 4].sum() == 4
    assert np.isnan(points[[8, 9]]).all() and np.isfinite(points[7]).all()


def test_track_markers_equal_the_numpy_steps(scene):
    """Claims of predictions 0.2 mm off (one marker claimed by one camera only, one whose
    6 px outlier view is rejected, one far off its expectation): track_markers gives
    triangulate's points where within the 3-D gate (NaN else), its n_views and the flags
    of Tracker.process's numpy steps (two views, view rejected, few views)."""
    from irtrack.marker_flags import MARKER_FEW_VIEWS, MARKER_TWO_VIEWS, MARKER_VIEW_REJECTED

    ra, X, _, _ = scene
    rng = np.random.default_rng(5)
    px = ra.project(X) + rng.normal(0, 0.1, (5, len(X), 2))
    px[2, 4] += 6.0
    nrm = ra.undistort(px)
    nrm[:4, 8] = np.nan  # one camera
    nrm[:3, 6] = np.nan  # two cameras
    expected = X + rng.normal(0, 0.2, X.shape)
    expected[10] += 5.0  # beyond its gate
    gate = np.full(len(X), 1.5)
    matched = np.isfinite(nrm[..., 0])
    m = len(X)
    points, reproj, n_views = np.empty((m, 3)), np.empty(m), np.empty(m, np.int64)
    flags, used, err, ok = np.empty(m, np.uint8), np.empty((5, m), bool), np.empty((5, m)), \
        np.empty(m, bool)
    track_markers(ra.extrinsics, ra.focal_px, nrm, matched, expected, gate, 1, 1.4, points,
                  reproj, n_views, flags, used, err, ok, np.zeros(5))
    tri = triangulate(ra, nrm, iterations=1, max_view_error_px=1.4, start_world_mm=expected)
    d = tri.points_world_mm - expected
    want_ok = (d * d).sum(axis=1) <= gate**2
    np.testing.assert_array_equal(ok, want_ok)
    np.testing.assert_allclose(points[ok], tri.points_world_mm[ok], rtol=0, atol=1e-9)
    assert np.isnan(points[~ok]).all() and np.isnan(reproj[~ok]).all()
    np.testing.assert_array_equal(n_views, tri.n_views)
    n_matched = matched.sum(axis=0)
    want = np.zeros(m, np.uint8)
    want[want_ok & (tri.n_views == 2)] |= MARKER_TWO_VIEWS
    want[want_ok & (tri.n_views < n_matched)] |= MARKER_VIEW_REJECTED
    want[n_matched < 2] |= MARKER_FEW_VIEWS
    np.testing.assert_array_equal(flags, want)
    assert flags[4] & MARKER_VIEW_REJECTED and flags[6] & MARKER_TWO_VIEWS
    assert flags[8] & MARKER_FEW_VIEWS and not ok[10]
