"""The compiled projection and undistortion of a rig (irtrack.records.camera_kernels)
against their numpy twins on the default rig with seeded noise (fixture rig_scene:
tests/irtrack/conftest.py)."""

import cv2
import numpy as np

from irtrack.records.camera_kernels import UNDISTORT_ITERATIONS, project_pixels, undistort_pixels


def test_undistort_equals_cv2(rig_scene):
    """27 x 5 noisy pixels, a camera with fewer: equal to cv2.undistortPoints with 10
    fixed-point steps bit for bit (the same operations), NaN beyond the counts."""
    ra, X, dist, _ = rig_scene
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


def test_project_equals_camera_project(rig_scene):
    """Projection of the wing, a NaN point and one behind the cameras: equal to
    Camera.project (camera.project_camera_points) to <= 1e-9 px (measured 2e-13: the
    camera transform summed in another order), NaN where it is."""
    ra, X, dist, rig = rig_scene
    pts = np.vstack([X, [np.nan] * 3, [0.0, 0.0, -5000.0]])  # the cameras look up
    out = np.empty((5, len(pts), 2))
    project_pixels(ra.extrinsics, ra.matrix, dist, pts, out)
    np.testing.assert_allclose(out[:, :-2], rig.project(X), rtol=0, atol=1e-9)
    assert np.isnan(out[:, -2:]).all()
