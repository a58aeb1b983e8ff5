"""The tracker's per-set marker measurement in compiled code (Tracker.process).

    track_markers   the claimed observations of m markers triangulated from their
                    expectations (triangulate.kernels.triangulate_start), gated in 3-D,
                    flagged (MARKER_TWO_VIEWS, MARKER_VIEW_REJECTED, MARKER_FEW_VIEWS);
                    its numpy twin is Tracker.process's numpy steps
                    (tests/irtrack/pipeline/test_kernels.py)

Arrays: observations (n_cams, m, 2) ideal normalised, NaN where none; world points (m, 3)
[mm]; extrinsics (n_cams, 3, 4) [R | t]; focal_px (n_cams,).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from irtrack.records.marker_flags import MARKER_FEW_VIEWS, MARKER_TWO_VIEWS, MARKER_VIEW_REJECTED
from irtrack.triangulate.kernels import triangulate_start


@njit(cache=True, error_model="numpy")
def track_markers(extrinsics, focal_px, normalised, matched, expected_world_mm, gate_mm,
                  iterations, max_view_error_px, points, reproj, n_views, flags, used, err,
                  accepted, consistency_px):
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
                      max_view_error_px, 2, X, rms, n_views, used, err, consistency_px)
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
