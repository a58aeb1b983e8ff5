"""The tracker's per-set geometry in compiled code: undistort, project, claim, triangulate.

At 250 frame sets a second the tracking step works on arrays of (n_cams, n_markers); in
numpy each of its stages costs tens of microseconds of call overhead for a few hundred
flops. These kernels do the same arithmetic per point in one compiled call each, and each
has a numpy twin it is tested against (tests/irtrack/test_track_kernels.py):

    undistort_pixels    RigArrays.undistort (cv2.undistortPoints, 10 fixed-point steps)
    project_pixels      RigArrays.project (camera.project_camera_points)
    claim_nearest       correspond.match_predictions (its one-to-one resolution, when two
                        predictions claim one observation, stays in numpy: rare)
    triangulate_start   triangulation.triangulate, method "reweighted" from a start
    gather_claims, track_markers   the tracker's claimed observations and its markers of
                        the set (Tracker.process's numpy steps, the pipeline tests)

Arrays: observations (n_cams, n, 2) ideal normalised coordinates or distorted pixels (u, v)
[px], NaN where none; world points (m, 3) [mm]; extrinsics (n_cams, 3, 4) [R | t];
matrix (n_cams, 3, 3) K [px]; dist (n_cams, 5) k1 k2 p1 p2 k3; focal_px (n_cams,).
Sums run in loops, numpy's in matrix products, so the pairs agree to rounding.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from irtrack.records.marker_flags import MARKER_FEW_VIEWS, MARKER_TWO_VIEWS, MARKER_VIEW_REJECTED
from irtrack.triangulate.kernels import triangulate_start


@njit(cache=True, error_model="numpy")
def track_markers(extrinsics, focal_px, normalised, matched, expected_world_mm, gate_mm,
                  iterations, max_view_error_px, points, reproj, n_views, flags, used, err,
                  accepted):
    """The tracker's per-set measurement of m markers from their claimed observations
    (normalised (n_cams, m, 2), NaN = none; matched (n_cams, m) bool): triangulate_start
    from the expectations (m, 3) [mm], accepted (m,) <- within gate_mm (m,) [mm] of the
    expectation; points (m, 3) [mm] and reproj (m,) [px] <- the accepted ones (NaN else),
    n_views (m,) <- the triangulation's, flags (m,) uint8 <- MARKER_TWO_VIEWS (accepted from
    two views), MARKER_VIEW_REJECTED (accepted with fewer views than claimed),
    MARKER_FEW_VIEWS (fewer than two claimed); used, err as triangulate_start's."""
    m = normalised.shape[1]
    X = np.empty((m, 3))
    rms = np.empty(m)
    triangulate_start(extrinsics, focal_px, normalised, expected_world_mm, iterations,
                      max_view_error_px, 2, X, rms, n_views, used, err)
    for j in range(m):
        d0 = X[j, 0] - expected_world_mm[j, 0]
        d1 = X[j, 1] - expected_world_mm[j, 1]
        d2 = X[j, 2] - expected_world_mm[j, 2]
        ok = d0 * d0 + d1 * d1 + d2 * d2 <= gate_mm[j] ** 2  # NaN -> False
        accepted[j] = ok
        n_matched = 0
        for c in range(normalised.shape[0]):
            n_matched += matched[c, j]
        f = 0
        if ok:
            points[j, 0], points[j, 1], points[j, 2] = X[j, 0], X[j, 1], X[j, 2]
            reproj[j] = rms[j]
            if n_views[j] == 2:
                f |= MARKER_TWO_VIEWS
            if n_views[j] < n_matched:
                f |= MARKER_VIEW_REJECTED
        else:
            points[j, 0], points[j, 1], points[j, 2] = np.nan, np.nan, np.nan
            reproj[j] = np.nan
        if n_matched < 2:
            f |= MARKER_FEW_VIEWS
        flags[j] = f
