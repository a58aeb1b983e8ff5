"""The compiled reweighted triangulation (irtrack.triangulate.kernels) against
triangulate, with bad-view rejection, outliers and gaps."""

import numpy as np
import pytest

from irtrack.triangulate.kernels import triangulate_start
from irtrack.triangulate.triangulation import triangulate


@pytest.mark.parametrize("iterations", [1, 2])
def test_triangulation_equals_numpy_triangulate(rig_scene, iterations):
    """0.1 px noise, a 6 px outlier view (rejected), points seen twice, once (NaN) and
    never, a start 0.2 mm off, one NaN start: equal to triangulate(..., start_world_mm)
    to <= 1e-9 mm and px (measured ~1e-12: normal equations summed in another order), the
    same views used and counts."""
    ra, X, _, _ = rig_scene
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
