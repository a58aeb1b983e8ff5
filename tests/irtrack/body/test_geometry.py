"""Euler convention and the rigid fit."""

import numpy as np
import pytest

from irtrack.body.geometry import (
    euler_from_rotation,
    rigid_fit,
    rot_x,
    rot_y,
    rot_z,
    rotation_from_euler,
)


@pytest.mark.parametrize("angles", [(0.1, -0.2, 0.3), (-1.2, 0.7, -2.9), (0.0, 0.0, 0.0)])
def test_euler_round_trip(angles):
    R = rotation_from_euler(*angles)
    np.testing.assert_allclose(euler_from_rotation(R), angles, atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_euler_order_is_pitch_then_roll_then_yaw():
    t, f, p = 0.3, 0.2, 0.1
    np.testing.assert_allclose(rotation_from_euler(t, f, p), rot_y(t) @ rot_x(f) @ rot_z(p))
    # a pure pitch tilts the chordwise x axis about the spanwise y axis
    np.testing.assert_allclose(rotation_from_euler(t, 0, 0) @ [1, 0, 0],
                               [np.cos(t), 0, -np.sin(t)], atol=1e-15)


def test_rigid_fit_recovers_transform_and_ignores_nan():
    rng = np.random.default_rng(4)
    a = rng.normal(0, 500, (6, 3))
    R = rotation_from_euler(0.4, -0.3, 1.1)
    t = np.array([10.0, -20.0, 30.0])
    b = a @ R.T + t
    b[2] = np.nan
    R_fit, t_fit = rigid_fit(a, b)
    np.testing.assert_allclose(R_fit, R, atol=1e-12)
    np.testing.assert_allclose(t_fit, t, atol=1e-9)
    assert np.linalg.det(R_fit) == pytest.approx(1.0)


def test_rigid_fit_never_returns_a_reflection():
    a = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    mirrored = a * [1, 1, -1]
    R, _ = rigid_fit(a, mirrored)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_weighted_rigid_fit_with_equal_weights_equals_the_unweighted_core():
    """Equal weights and no weights give the same fit to 1e-12 (measured ~1e-16)."""
    rng = np.random.default_rng(9)
    a = rng.normal(0, 300, (5, 3))
    b = a @ rotation_from_euler(-0.2, 0.5, 0.9).T + [1.0, 2.0, 3.0] + rng.normal(0, 0.1, (5, 3))
    R0, t0 = rigid_fit(a, b)
    R1, t1 = rigid_fit(a, b, weights=np.full(5, 2.5))
    np.testing.assert_allclose(R1, R0, atol=1e-12)
    np.testing.assert_allclose(t1, t0, atol=1e-9)
    # the weighted fit leans towards the heavily weighted points
    w = np.array([1.0, 1.0, 1.0, 1.0, 100.0])
    R2, t2 = rigid_fit(a, b, weights=w)
    r_eq = np.linalg.norm(a[4] @ R0.T + t0 - b[4])
    r_w = np.linalg.norm(a[4] @ R2.T + t2 - b[4])
    assert r_w < r_eq
