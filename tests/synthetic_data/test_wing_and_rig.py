"""The SmartX-like wing layout and the default five-camera rig."""

import numpy as np
import pytest

from irtrack.records.errors import ConfigError
from irtrack.records.markers import MarkerLayout
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import (
    BASELINE_POSE,
    WingMotion,
    default_layout,
    led_normals_world,
    marker_positions_body,
    marker_positions_world,
)


def test_layout_has_27_leds_with_a_self_labelling_triad():
    layout = default_layout()
    assert len(layout) == 27 and layout.n_stations == 12
    assert sum(r == "trailing_edge" for r in layout.roles) == 12
    assert sum(r == "fixed" for r in layout.roles) == 12
    p = layout.body_mm[layout.body_frame_indices]
    d = sorted(np.linalg.norm(p[[0, 0, 1]] - p[[1, 2, 2]], axis=1))
    assert min(np.diff(d)) > 100.0  # distinct by > 100 mm: the triad labels itself


def test_scene_toml_round_trip(tmp_path):
    layout = default_layout()
    layout.save(tmp_path / "scene.toml")
    back = MarkerLayout.load(tmp_path / "scene.toml")
    assert back.names == layout.names and back.roles == layout.roles
    np.testing.assert_array_equal(back.body_mm, layout.body_mm)
    np.testing.assert_array_equal(back.trailing_edge_indices, layout.trailing_edge_indices)


def test_displacements_move_only_trailing_edge_leds():
    layout = default_layout()
    z = np.linspace(-4, 4, 12)
    p = marker_positions_body(layout, z)
    te = layout.trailing_edge_indices
    np.testing.assert_allclose(p[te, 2] - layout.body_mm[te, 2], z, atol=1e-12)
    others = np.setdiff1d(np.arange(27), te)
    np.testing.assert_array_equal(p[others], layout.body_mm[others])
    assert np.all(p[te, 0] <= layout.body_mm[te, 0])  # arc: the LED moves slightly forward
    assert marker_positions_body(layout, np.zeros((5, 4, 12))).shape == (5, 4, 27, 3)


def test_world_positions_follow_the_pose():
    layout = default_layout()
    pose = WingMotion(pitch_amplitude_deg=1.0, heave_amplitude_mm=0.5).pose_at(0.13)
    X = marker_positions_world(layout, np.zeros(12), pose)
    back = (X - pose.r_BC_mm) @ pose.R_world_from_body
    np.testing.assert_allclose(back, layout.body_mm, atol=1e-9)
    n = led_normals_world(layout, BASELINE_POSE)
    assert np.all(n[:, 2] < -0.99)  # emitting down, towards the cameras


@pytest.mark.parametrize("n_cameras", [2, 3, 5, 8])
def test_every_led_is_seen_by_at_least_three_cameras(n_cameras):
    """Baseline pose: every LED projects inside every camera (margin 20 px) for 5
    cameras; >= min(3, n) for other counts."""
    rig = default_rig(n_cameras)
    X = marker_positions_world(default_layout(), np.zeros(12))
    seen = np.sum([cam.in_image(cam.project(X), 20.0) for cam in rig], axis=0)
    assert seen.min() >= min(3, n_cameras)


def test_default_rig_is_prime_x_41_like():
    rig = default_rig()
    assert len(rig) == 5
    for cam in rig:
        assert cam.size_px == (2048, 2048)
        fov = 2 * np.degrees(np.arctan(1024 / cam.matrix[0, 0]))
        assert fov == pytest.approx(51.0, abs=0.1)
        d = np.linalg.norm(cam.center_world_mm - [0, 0, -15])
        assert d == pytest.approx(2000.0, abs=1e-6)


def test_other_resolutions_keep_the_field_of_view():
    cam = default_rig(3, (752, 480))[1]
    assert cam.size_px == (752, 480)
    assert 2 * np.degrees(np.arctan(376 / cam.matrix[0, 0])) == pytest.approx(51.0, abs=0.1)


@pytest.mark.parametrize("n, res", [(1, (2048, 2048)), (5, (4, 4))])
def test_bad_rig_requests_are_refused(n, res):
    with pytest.raises(ConfigError):
        default_rig(n, res)
