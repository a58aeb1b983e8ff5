"""Camera model: each stage, the whole projection against OpenCV, round trips."""

import cv2
import numpy as np
import pytest

from irtrack.records.camera import (
    Camera,
    camera_to_normalised,
    distort_normalised,
    look_at_rotation,
    normalised_to_pixels,
    pixels_to_normalised,
    rodrigues_from_rotation,
    rotation_from_rodrigues,
    undistort_normalised,
)
from irtrack.records.errors import CalibrationError, ShapeError

DIST = np.array([-0.08, 0.02, 3e-4, -2e-4, 0.004])


def make_camera(dist=DIST) -> Camera:
    K = np.array([[2100.0, 0.0, 1030.2], [0.0, 2095.0, 1019.7], [0.0, 0.0, 1.0]])
    center = np.array([400.0, -300.0, -1900.0])
    return Camera.from_pose("cam", (2048, 2048), K, look_at_rotation(center, [0, 0, 0]),
                            center, dist=dist)


@pytest.fixture
def points():
    return np.random.default_rng(1).normal(0.0, 400.0, size=(500, 3))


def test_project_matches_opencv(points):
    """Whole projection equals cv2.projectPoints (measured 8e-13 px max)."""
    cam = make_camera()
    ref, _ = cv2.projectPoints(points, cam.rvec, cam.tvec_mm, cam.matrix, cam.dist)
    assert np.abs(cam.project(points) - ref.reshape(-1, 2)).max() < 1e-9


def test_project_is_composition_of_stages(points):
    cam = make_camera()
    parts = normalised_to_pixels(
        distort_normalised(camera_to_normalised(cam.world_to_camera(points)), cam.dist),
        cam.matrix)
    np.testing.assert_array_equal(cam.project(points), parts)


@pytest.mark.parametrize("shape", [(3,), (7, 3), (2, 5, 3)])
def test_project_broadcasts_leading_dims(shape):
    cam = make_camera()
    X = np.random.default_rng(2).normal(0, 100, size=shape)
    uv = cam.project(X)
    assert uv.shape == shape[:-1] + (2,)
    np.testing.assert_allclose(uv.reshape(-1, 2), cam.project(X.reshape(-1, 3)), atol=1e-12)


def test_points_behind_camera_are_nan():
    cam = make_camera()
    behind = cam.center_world_mm - 100.0 * cam.R_camera_from_world[2]  # along -optical axis
    assert np.all(np.isnan(cam.project(behind)))
    assert np.all(np.isnan(cam.project(np.array([np.nan, 0.0, 0.0]))))


def test_wrong_shape_is_refused():
    with pytest.raises(ShapeError, match=r"expected shape \(\.\.\., 3\)"):
        make_camera().project(np.zeros((4, 2)))


def test_undistort_inverts_distort():
    """Newton undistortion is exact to 1e-13 over the whole sensor (OpenCV's default
    undistortPoints is only ~1e-4 there)."""
    xy = np.random.default_rng(3).uniform(-0.5, 0.5, size=(1000, 2))
    back = undistort_normalised(distort_normalised(xy, DIST), DIST)
    assert np.abs(back - xy).max() < 1e-13


def test_undistort_pixels_round_trip(points):
    cam = make_camera()
    np.testing.assert_allclose(cam.undistort_pixels(cam.project(points)),
                               cam.project_undistorted(points), atol=1e-12)
    uv = cam.project(points)
    np.testing.assert_allclose(normalised_to_pixels(pixels_to_normalised(uv, cam.matrix),
                                                    cam.matrix), uv, atol=1e-9)


def test_rays_pass_through_points(points):
    cam = make_camera()
    origin, d = cam.rays_world(cam.project(points))
    v = points - origin
    perpendicular = v - np.sum(v * d, axis=-1, keepdims=True) * d
    assert np.abs(np.linalg.norm(perpendicular, axis=-1)).max() < 1e-7


def test_projection_matrix_without_distortion(points):
    cam = make_camera(dist=np.zeros(5))
    h = np.c_[points, np.ones(len(points))] @ cam.projection_matrix.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], cam.project(points), atol=1e-9)


def test_rodrigues_matches_opencv():
    for rvec in (np.array([0.1, -0.4, 2.0]), np.array([3.1, 0.0, 0.05]), np.zeros(3)):
        np.testing.assert_allclose(rotation_from_rodrigues(rvec), cv2.Rodrigues(rvec)[0],
                                   atol=1e-14)
        np.testing.assert_allclose(rotation_from_rodrigues(rodrigues_from_rotation(
            rotation_from_rodrigues(rvec))), rotation_from_rodrigues(rvec), atol=1e-12)


def test_edits_return_new_cameras():
    cam = make_camera()
    moved = cam.with_pose(np.zeros(3), np.array([0.0, 0.0, 1000.0]))
    assert moved is not cam and not np.array_equal(moved.tvec_mm, cam.tvec_mm)
    with pytest.raises(ValueError):
        cam.matrix[0, 0] = 1.0  # read-only arrays


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"matrix": np.eye(2)}, "matrix expected shape"),
        ({"matrix": np.diag([-1.0, 1.0, 1.0])}, "fx, fy > 0"),
        ({"size_px": (0, 10)}, "size expected"),
        ({"rvec": [np.nan, 0, 0]}, "non-finite"),
    ],
)
def test_invalid_camera_is_refused(kwargs, message):
    base = {"name": "c", "size_px": (64, 48), "matrix": np.diag([50.0, 50.0, 1.0])}
    with pytest.raises(CalibrationError, match=message):
        Camera(**{**base, **kwargs})


def test_batched_projection_equals_each_camera_bit_for_bit():
    """project_camera_points with (n_cams, 1) intrinsics == Camera.project per camera (the
    same bits), NaN at and behind the camera."""
    from irtrack.records.camera import Camera, look_at_rotation, project_camera_points

    rng = np.random.default_rng(3)
    cams = [Camera.from_pose(f"c{i}", (2048, 2048),
                             [[1500.0 + 10 * i, 0.5 * i, 1020.0 + i], [0, 1502.0, 1030.0 - i],
                              [0, 0, 1]],
                             look_at_rotation([2000.0 * np.cos(i), 2000.0 * np.sin(i), -1500.0],
                                              [0, 0, 0]),
                             [2000.0 * np.cos(i), 2000.0 * np.sin(i), -1500.0],
                             [-0.1 * i, 0.02, 1e-3 * i, -2e-4, 0.001]) for i in range(3)]
    points = rng.normal(0, 300, (40, 3))
    points_camera = np.stack([c.world_to_camera(points) for c in cams])
    points_camera[1, 5, 2] = 0.0
    points_camera[2, 7, 2] = -10.0
    K = np.stack([c.matrix for c in cams])[:, None]
    dist = np.stack([c.dist for c in cams]).T[:, :, None]
    uv = project_camera_points(points_camera, K[..., 0, 0], K[..., 1, 1], K[..., 0, 2],
                               K[..., 1, 2], dist, K[..., 0, 1])
    for i, c in enumerate(cams):
        ok = points_camera[i, :, 2] > 0
        np.testing.assert_array_equal(uv[i, ok], c.project(points)[ok])
    assert np.isnan(uv[1, 5]).all() and np.isnan(uv[2, 7]).all()
