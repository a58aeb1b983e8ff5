"""Labeling against the layout (triad + nominal) and the batched Kalman filters."""

import numpy as np
import pytest

from irtrack.records.errors import ConfigError
from irtrack.records.marker_flags import MARKER_LOST, MARKER_PREDICTED, marker_flag_text
from irtrack.track.kalman import FilterpyMarkers, KalmanConfig, MarkerKalman
from irtrack.track.labeling import assign_3d, label_acquire, triad_candidates
from synthetic_data.wing import BASELINE_POSE, WingPose, default_layout, marker_positions_world


@pytest.fixture(scope="module")
def layout():
    return default_layout()


def test_acquire_labels_shuffled_points_and_leaves_ghosts(layout):
    """Morphed wing (|z| <= 8 mm), pitched 5 deg, 0.05 mm noise, shuffled, plus 3-D
    ghosts (one 25 mm below a marker's mirror, strays): every marker labeled right,
    no ghost labeled."""
    rng = np.random.default_rng(0)
    pose = WingPose.from_euler(np.deg2rad(5), np.deg2rad(-2), np.deg2rad(10), (30, -700, 40))
    X = marker_positions_world(layout, rng.uniform(-8, 8, 12), pose)
    X = X + rng.normal(0, 0.05, X.shape)
    ghosts = np.vstack([X[10] + [0, 0, -80.0], rng.uniform(-900, 900, (4, 3))])
    pts = np.vstack([X, ghosts])
    perm = rng.permutation(len(pts))
    labels = label_acquire(pts[perm], layout)
    assert labels.found.all()
    assert np.array_equal(perm[labels.point_of_marker], np.arange(len(layout)))
    # rotation of the triad fit within the noise
    assert np.abs(labels.R_world_from_body - pose.R_world_from_body).max() < 1e-3


def test_acquire_without_triad_labels_nothing(layout):
    X = marker_positions_world(layout, np.zeros(12))
    keep = np.ones(len(layout), bool)
    keep[layout.index("box_mid")] = False
    labels = label_acquire(X[keep], layout)
    assert not labels.found.any()


def test_triad_candidates_unique(layout):
    rng = np.random.default_rng(1)
    X = marker_positions_world(layout, np.zeros(12)) + rng.normal(0, 0.05, (27, 3))
    cands = triad_candidates(X, layout, 3.0)
    assert cands.tolist() == [list(layout.body_frame_indices)]


def test_batched_kalman_equals_filterpy():
    """Same predict/update sequence with gaps and a late start: state and covariance
    agree with one filterpy KalmanFilter per marker to 1e-9 (measured ~1e-13 relative)."""
    rng = np.random.default_rng(2)
    n = 6
    cfg = KalmanConfig(accel_std_mm_s2=3e3, meas_std_mm=0.05, init_vel_std_mm_s=100.0)
    ours, ref = MarkerKalman(n, cfg), FilterpyMarkers(n, cfg)
    truth = rng.normal(0, 100, (n, 3))
    vel = rng.normal(0, 50, (n, 3))
    ours.start(np.arange(n - 1), truth[:-1])
    ref.start(np.arange(n - 1), truth[:-1])
    for step in range(60):
        dt = 0.004 if step % 7 else 0.008
        truth = truth + vel * dt
        ours.predict(dt)
        ref.predict(dt)
        mask = rng.random(n) > 0.2
        mask[-1] = mask[-1] and step > 30
        z = truth + rng.normal(0, 0.05, truth.shape)
        if step == 31:
            ours.start([n - 1], z[-1:])
            ref.start([n - 1], z[-1:])
            mask[-1] = False
        ours.update(z, mask & ours.active)
        ref.update(z, mask & ref.active)
    assert np.allclose(ours.x, ref.x, rtol=1e-9, atol=1e-9)
    assert np.allclose(ours.P, ref.P, rtol=1e-9, atol=1e-12)
    # and the filter tracks: velocity error measured 16 mm/s max (true speeds ~50-100)
    assert np.abs(ours.x[:-1, 3:] - vel[:-1]).max() < 30.0


def test_kalman_config_validated():
    with pytest.raises(ConfigError, match="meas_std_mm"):
        KalmanConfig(meas_std_mm=-1.0)


def test_assign_3d_gated_one_to_one():
    pred = np.array([[0.0, 0, 0], [10, 0, 0], [np.nan, 0, 0]])
    pts = np.array([[10.2, 0, 0], [0.1, 0, 0], [5, 0, 0], [100, 0, 0]])
    rows, cols = assign_3d(pred, pts, 1.0)
    assert dict(zip(rows.tolist(), cols.tolist(), strict=True)) == {0: 1, 1: 0}
    rows, _ = assign_3d(pred, pts, 0.15)
    assert rows.tolist() == [0]


def test_flag_text():
    assert marker_flag_text(MARKER_PREDICTED | MARKER_LOST) == "predicted|lost"
    assert marker_flag_text(0) == ""


def test_baseline_pose_is_labeled(layout):
    X = marker_positions_world(layout, np.zeros(12), BASELINE_POSE)
    assert label_acquire(X, layout).found.all()
