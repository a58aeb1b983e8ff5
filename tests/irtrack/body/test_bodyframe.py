"""Body frame from the wing-box markers, Euler angles and z1..z12."""

import numpy as np
import pytest

from irtrack.body.bodyframe import Baseline, fit_body_frame, fit_indices
from irtrack.records.errors import SceneError
from irtrack.records.markers import MarkerLayout
from synthetic_data.wing import (
    WingPose,
    default_layout,
    marker_positions_body,
    marker_positions_world,
)


@pytest.fixture(scope="module")
def layout():
    return default_layout()


@pytest.mark.parametrize("fit", ["triad", "rigid"])
def test_exact_pose_euler_and_shape(layout, fit):
    pose = WingPose.from_euler(np.deg2rad(3.0), np.deg2rad(-1.5), np.deg2rad(2.0), (-210, -760, 5))
    z = np.linspace(-7, 9, 12)
    X = marker_positions_world(layout, z, pose)
    shape = Baseline(layout, fit=fit).shape(X)
    assert np.abs(shape.z_mm - z).max() < 1e-9
    assert np.allclose(shape.frame.euler_rad, pose.euler_rad, atol=1e-12)
    assert np.abs(shape.frame.r_BC_mm - pose.r_BC_mm).max() < 1e-9
    assert np.abs(shape.points_body_mm - marker_positions_body(layout, z)).max() < 1e-9
    assert shape.frame.fit_rms_mm < 1e-9


def test_rigid_fit_cuts_pitch_error(layout):
    """0.03 mm noise on every marker, 300 trials: z RMS error measured 0.074 mm with the
    triad alone (pitch lever 120 mm) and 0.030 mm with the fixed LEDs added."""
    rng = np.random.default_rng(0)
    X0 = marker_positions_world(layout, np.zeros(12))
    errs = {}
    for fit in ("triad", "rigid"):
        b = Baseline(layout, fit=fit)
        e = [b.shape(X0 + rng.normal(0, 0.03, X0.shape)).z_mm for _ in range(300)]
        errs[fit] = float(np.sqrt(np.mean(np.square(e))))
    assert errs["rigid"] < 0.6 * errs["triad"]
    assert errs["rigid"] < 0.05


def test_missing_triad_marker_gives_no_frame(layout):
    X = marker_positions_world(layout, np.zeros(12))
    X[layout.index("box_tip")] = np.nan
    shape = Baseline(layout).shape(X)
    assert shape.frame is None and np.isnan(shape.z_mm).all()
    assert np.isnan(shape.euler_deg).all()
    X = marker_positions_world(layout, np.zeros(12))
    X[layout.trailing_edge_indices[3]] = np.nan
    shape = Baseline(layout).shape(X)
    assert np.isnan(shape.z_mm[3]) and np.isfinite(np.delete(shape.z_mm, 3)).all()


def test_captured_baseline(layout):
    """A wing whose 'unmorphed' shape is offset by +1.2 mm at station 5: against the
    nominal baseline z5 reads 1.2, against the captured one 0."""
    z = np.zeros(12)
    z[4] = 1.2
    X = marker_positions_world(layout, z)
    nominal = Baseline(layout).shape(X)
    assert nominal.z_mm[4] == pytest.approx(1.2, abs=1e-9)
    captured = Baseline.capture(layout, np.stack([nominal.points_body_mm] * 3))
    assert np.abs(captured.shape(X).z_mm).max() < 1e-9


def test_fit_indices_and_errors(layout):
    assert len(fit_indices(layout, "triad")) == 3
    assert len(fit_indices(layout, "rigid")) == 15
    with pytest.raises(SceneError, match="body-frame fit"):
        fit_indices(layout, "all")
    assert fit_body_frame(np.full((27, 3), np.nan), layout) is None


def test_scene_without_body_frame_markers_is_refused(tmp_path, layout):
    doc = layout.to_toml_dict()
    del doc["scene"]["body_frame_markers"]
    import tomli_w

    path = tmp_path / "scene.toml"
    path.write_bytes(tomli_w.dumps(doc).encode())
    with pytest.raises(SceneError, match="body_frame_markers"):
        MarkerLayout.load(path)
