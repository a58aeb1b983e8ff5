"""A rig's projection and undistortion in compiled code (RigArrays.project, .undistort).

    undistort_pixels      cv2.undistortPoints' fixed point, 10 steps (its numpy/cv2 twin)
    project_pixels        camera.project_camera_points, per camera and point
    normalised_in_camera  a world point's ideal normalised coordinates in camera c

Arrays: pixels (n_cams, n, 2) distorted (u, v) [px], NaN where none; world points (m, 3)
[mm]; extrinsics (n_cams, 3, 4) [R | t]; matrix (n_cams, 3, 3) K [px]; dist (n_cams, 5)
k1 k2 p1 p2 k3. Tested against the twins in tests/irtrack/records/test_camera_kernels.py.
"""

from __future__ import annotations

import numpy as np
from numba import njit

UNDISTORT_ITERATIONS = 10  # RigArrays.undistort's cv2 criteria: 10 fixed-point steps


@njit(cache=True, error_model="numpy")
def undistort_pixels(matrix, dist, pixels, counts, iterations, out):
    """out (n_cams, max_n, 2) <- the ideal normalised coordinates of pixels (n_cams, max_n,
    2) [px], the first counts[c] of camera c (NaN beyond them and where the pixel is NaN).

    cv2.undistortPoints' fixed point (it ignores a skew term, and so does this):
    x0 = (u - cx) / fx; x <- (x0 - tangential(x)) / radial(x), `iterations` times, left at
    x0 when the radial factor turns negative.
    """
    for c in range(pixels.shape[0]):
        fx, fy, cx, cy = matrix[c, 0, 0], matrix[c, 1, 1], matrix[c, 0, 2], matrix[c, 1, 2]
        ifx, ify = 1.0 / fx, 1.0 / fy
        k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
        for i in range(pixels.shape[1]):
            if i >= counts[c]:
                out[c, i, 0] = np.nan
                out[c, i, 1] = np.nan
                continue
            x0 = (pixels[c, i, 0] - cx) * ifx
            y0 = (pixels[c, i, 1] - cy) * ify
            x, y = x0, y0
            for _ in range(iterations):
                r2 = x * x + y * y
                # 1 / (1 + k1 r^2 + k2 r^4 + k3 r^6)
                icdist = 1.0 / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2)
                if icdist < 0:
                    x, y = x0, y0
                    break
                dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
                dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
                x = (x0 - dx) * icdist
                y = (y0 - dy) * icdist
            out[c, i, 0] = x
            out[c, i, 1] = y


@njit(cache=True, error_model="numpy")
def project_pixels(extrinsics, matrix, dist, points_world_mm, out):
    """out (n_cams, m, 2) <- the distorted pixels (u, v) [px] of points (m, 3) [mm] in
    every camera (camera.project_camera_points, operation for operation); NaN behind a
    camera or where a point is NaN."""
    for c in range(extrinsics.shape[0]):
        fx, fy, cx, cy = matrix[c, 0, 0], matrix[c, 1, 1], matrix[c, 0, 2], matrix[c, 1, 2]
        skew = matrix[c, 0, 1]
        k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
        for j in range(points_world_mm.shape[0]):
            x, y, z = normalised_in_camera(extrinsics, c, points_world_mm[j, 0],
                                           points_world_mm[j, 1], points_world_mm[j, 2])
            if not z > 0:
                out[c, j, 0] = np.nan
                out[c, j, 1] = np.nan
                continue
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            out[c, j, 0] = fx * xd + skew * yd + cx
            out[c, j, 1] = fy * yd + cy


@njit(cache=True, error_model="numpy")
def normalised_in_camera(extrinsics, c, X, Y, Z):
    """Ideal normalised (x, y) of a world point in camera c and its depth z [mm]."""
    xc = extrinsics[c, 0, 0] * X + extrinsics[c, 0, 1] * Y + extrinsics[c, 0, 2] * Z \
        + extrinsics[c, 0, 3]
    yc = extrinsics[c, 1, 0] * X + extrinsics[c, 1, 1] * Y + extrinsics[c, 1, 2] * Z \
        + extrinsics[c, 1, 3]
    z = extrinsics[c, 2, 0] * X + extrinsics[c, 2, 1] * Y + extrinsics[c, 2, 2] * Z \
        + extrinsics[c, 2, 3]
    return xc / z, yc / z, z
