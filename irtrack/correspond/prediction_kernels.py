"""The prediction claims in compiled code (correspond.predictions.claim_predictions).

    claim_nearest   each prediction's nearest observation per camera inside the gate
                    (match_predictions' numpy twin)
    gather_claims   the claimed observations as (n_cams, m, 2), the taken ones marked

Arrays as records.camera_kernels': observations (n_cams, n, 2) ideal normalised, NaN where
none; world points (m, 3) [mm]; extrinsics (n_cams, 3, 4); focal_px (n_cams,).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from irtrack.records.camera_kernels import normalised_in_camera


@njit(cache=True, error_model="numpy")
def claim_nearest(extrinsics, focal_px, obs, points_world_mm, gate_px, nearest, ok, claims):
    """Per camera and point (m, 3) [mm] the nearest observation (obs (n_cams, max_n, 2)
    normalised) of its projection, claimed when within gate_px (m,) [px] (undistorted
    pixels): nearest (n_cams, m) int64 <- its index (0 if none), ok (n_cams, m) bool <-
    claimed, claims (n_cams, max_n) int64 <- how many points claim each observation.
    A point behind the camera, NaN, or with a NaN gate claims nothing."""
    n_cams, n_max = obs.shape[0], obs.shape[1]
    for c in range(n_cams):
        for i in range(n_max):
            claims[c, i] = 0
        for j in range(points_world_mm.shape[0]):
            x, y, z = normalised_in_camera(extrinsics, c, points_world_mm[j, 0],
                                           points_world_mm[j, 1], points_world_mm[j, 2])
            best = np.inf
            arg = 0
            if z > 0:
                for i in range(n_max):
                    dx = x - obs[c, i, 0]
                    dy = y - obs[c, i, 1]
                    d2 = dx * dx + dy * dy
                    if d2 < best:  # NaN never is: the first nearest on ties
                        best = d2
                        arg = i
            g = gate_px[j] / focal_px[c]
            nearest[c, j] = arg
            ok[c, j] = best <= g * g
            if ok[c, j]:
                claims[c, arg] += 1


@njit(cache=True, error_model="numpy")
def gather_claims(obs, nearest, ok, normalised, taken):
    """normalised (n_cams, m, 2) <- each point's claimed observation (obs (n_cams, max_n,
    2)), NaN where it claims none; taken (n_cams, max_n) <- the observations claimed."""
    for c in range(obs.shape[0]):
        for i in range(obs.shape[1]):
            taken[c, i] = False
        for j in range(nearest.shape[1]):
            if ok[c, j]:
                normalised[c, j, 0] = obs[c, nearest[c, j], 0]
                normalised[c, j, 1] = obs[c, nearest[c, j], 1]
                taken[c, nearest[c, j]] = True
            else:
                normalised[c, j, 0] = np.nan
                normalised[c, j, 1] = np.nan
