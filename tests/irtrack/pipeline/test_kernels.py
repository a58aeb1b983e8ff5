"""The tracker's compiled per-set marker measurement (irtrack.pipeline.kernels) against
Tracker.process's numpy steps."""

import numpy as np

from irtrack.pipeline.kernels import track_markers
from irtrack.triangulate.triangulation import triangulate


def test_track_markers_equal_the_numpy_steps(rig_scene):
    """Claims of predictions 0.2 mm off (one marker claimed by one camera only, one whose
    6 px outlier view is rejected, one far off its expectation): track_markers gives
    triangulate's points where within the 3-D gate (NaN else), its n_views and the flags
    of Tracker.process's numpy steps (two views, view rejected, few views)."""
    from irtrack.records.marker_flags import (
        MARKER_FEW_VIEWS,
        MARKER_TWO_VIEWS,
        MARKER_VIEW_REJECTED,
    )

    ra, X, _, _ = rig_scene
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
