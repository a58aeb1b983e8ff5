"""Cross-view correspondence of unlabeled points: shuffled truth, ghosts, gating."""

import numpy as np
import pytest

from irtrack.correspond.predictions import match_predictions
from irtrack.correspond.search import (
    CorrespondConfig,
    correspond,
    correspond_reference,
    epipolar_distance_px,
)
from irtrack.records.errors import ConfigError
from irtrack.records.rig import RigArrays
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import default_layout, marker_positions_world


def shuffled_views(ra, X, rng, noise_px=0.05, ghosts_per_camera=0):
    """Per camera: permuted noisy projections (+ random ghosts); truth id per
    observation (-1 for a ghost)."""
    px = ra.project(X) + rng.normal(0, noise_px, (len(ra), len(X), 2))
    obs, ids = [], []
    for k in range(len(ra)):
        perm = rng.permutation(len(X))
        p = np.concatenate([px[k, perm], rng.uniform(50, 2000, (ghosts_per_camera, 2))])
        obs.append(ra.undistort_camera(k, p))
        ids.append(np.concatenate([perm, -np.ones(ghosts_per_camera, int)]))
    return obs, ids


@pytest.fixture(scope="module")
def wing():
    return marker_positions_world(default_layout(), np.linspace(-6, 6, 12))


@pytest.mark.parametrize("n_cams", [5, 4, 3])
def test_all_markers_found_with_consistent_observations(wing, n_cams):
    """Every point groups observations of one marker only; no ghost used; 3-D error
    at the noise level (measured max 0.11 mm for 0.05 px, 5 cameras)."""
    ra = RigArrays.from_rig(default_rig(n_cams))
    rng = np.random.default_rng(n_cams)
    obs, ids = shuffled_views(ra, wing, rng, ghosts_per_camera=4)
    c = correspond(ra, obs)
    assert len(c) == len(wing)
    truth_of_point = []
    for j in range(len(c)):
        lab = {int(ids[k][c.index[k, j]]) for k in range(n_cams) if c.triangulation.used[k, j]}
        assert len(lab) == 1 and -1 not in lab
        truth_of_point.append(lab.pop())
    assert sorted(truth_of_point) == list(range(len(wing)))
    err = np.linalg.norm(c.points_world_mm - wing[truth_of_point], axis=1)
    assert err.max() < 0.3
    # each observation used at most once
    for k in range(n_cams):
        used = c.index[k, c.triangulation.used[k]]
        assert len(used) == len(set(used.tolist()))


def test_ghost_seen_by_two_views_only_is_rejected(wing):
    """A 3-D stray point visible in only two cameras is a ghost: not reported with
    min_views = 3, reported (flagged by n_views = 2) when two-view points are allowed."""
    ra = RigArrays.from_rig(default_rig())
    ghost = wing.mean(axis=0) + np.array([30.0, 60.0, -300.0])
    gpx = ra.project(ghost[None])[:, 0]
    obs, _ = shuffled_views(ra, wing, np.random.default_rng(1))
    for k in (1, 3):
        obs[k] = np.concatenate([obs[k], ra.undistort_camera(k, gpx[k][None])])
    c = correspond(ra, obs)
    assert len(c) == len(wing)
    assert np.linalg.norm(c.points_world_mm - ghost, axis=1).min() > 100
    c2 = correspond(ra, obs, CorrespondConfig(allow_two_view=True))
    d = np.linalg.norm(c2.points_world_mm - ghost, axis=1)
    assert d.min() < 0.1 and c2.triangulation.n_views[np.argmin(d)] == 2


def test_epipolar_distance_small_for_true_pairs_only(wing):
    ra = RigArrays.from_rig(default_rig())
    nrm = ra.undistort(ra.project(wing))
    d = epipolar_distance_px(ra.extrinsics, ra.focal_px, 0, 2, nrm[0], nrm[2])
    assert np.diag(d).max() < 1e-6
    assert np.median(d[~np.eye(len(wing), dtype=bool)]) > 5.0


def test_available_mask_restricts_search(wing):
    ra = RigArrays.from_rig(default_rig())
    obs, _ = shuffled_views(ra, wing, np.random.default_rng(2))
    avail = [np.zeros(len(o), bool) for o in obs]
    assert len(correspond(ra, obs, available=avail)) == 0
    avail = [np.arange(len(o)) < 5 for o in obs]  # different markers per camera
    assert len(correspond(ra, obs, available=avail)) <= 5


def test_match_predictions_one_to_one_and_gated(wing):
    """Predictions 0.3 mm off claim their own marker in every view; a prediction
    between two markers takes at most one; a far prediction claims nothing."""
    ra = RigArrays.from_rig(default_rig())
    rng = np.random.default_rng(7)
    obs, ids = shuffled_views(ra, wing, rng)
    pred = wing + rng.normal(0, 0.3, wing.shape)
    m = match_predictions(ra, obs, pred, 3.0)
    assert m.matched.all()
    for k in range(len(ra)):
        assert np.array_equal(ids[k][m.index[k]], np.arange(len(wing)))
    # duplicate prediction of marker 5: the camera's observation goes to one of them
    pred2 = np.vstack([pred, pred[5] + 0.5, [np.nan] * 3, wing[0] + 500.0])
    m2 = match_predictions(ra, obs, pred2, 3.0)
    for k in range(len(ra)):
        claimed = m2.index[k, m2.matched[k]]
        assert len(claimed) == len(set(claimed.tolist()))
    assert m2.matched[:, 5].sum() + m2.matched[:, len(wing)].sum() == len(ra)
    assert not m2.matched[:, -2:].any()


def test_config_validated():
    with pytest.raises(ConfigError, match="epipolar_tol_px"):
        CorrespondConfig(epipolar_tol_px=0)
    cfg = CorrespondConfig.from_calibration({"reprojection_rms_px": 0.5})
    assert cfg.epipolar_tol_px == pytest.approx(2.4)
    assert CorrespondConfig.from_calibration({"reprojection_rms_px": None}).reproj_tol_px == \
        pytest.approx(1.4)


@pytest.mark.parametrize("n_cams, copies", [(5, 1), (8, 2), (12, 2)])
def test_compiled_search_equals_the_numpy_reference(n_cams, copies):
    """Shuffled noisy views of one or two copies of the wing (27 or 54 markers) with 5
    ghosts per camera and a few observations dropped, three-view and two-view passes, an
    `available` mask: correspond (compiled, indexed) finds the same points with the same
    observations as correspond_reference (exhaustive numpy) and the same points to
    <= 1e-9 mm (measured ~1e-12: normal equations summed in another order)."""
    ra = RigArrays.from_rig(default_rig(n_cams))
    base = marker_positions_world(default_layout(), np.linspace(-6, 6, 12))
    X = np.concatenate([base + [45.0 * c, 0.0, -25.0 * c] for c in range(copies)])
    rng = np.random.default_rng(n_cams)
    obs, _ = shuffled_views(ra, X, rng, ghosts_per_camera=5)
    obs = [o[rng.random(len(o)) > 0.05] for o in obs]
    available = [rng.random(len(o)) > 0.1 for o in obs]
    for config in (CorrespondConfig(), CorrespondConfig(allow_two_view=True)):
        for avail in (None, available):
            a = correspond(ra, obs, config, avail)
            b = correspond_reference(ra, obs, config, avail)
            assert len(a) == len(b) >= 0.8 * len(X)
            np.testing.assert_array_equal(a.triangulation.used, b.triangulation.used)
            np.testing.assert_array_equal(np.where(a.triangulation.used, a.index, -1),
                                          np.where(b.triangulation.used, b.index, -1))
            np.testing.assert_allclose(a.points_world_mm, b.points_world_mm, rtol=0, atol=1e-9)
