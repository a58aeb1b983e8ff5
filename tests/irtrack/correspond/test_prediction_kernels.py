"""The compiled prediction claims (irtrack.correspond.prediction_kernels) against
match_predictions, with ghosts, a NaN, a far and a duplicated prediction."""

import numpy as np

from irtrack.correspond.prediction_kernels import claim_nearest
from irtrack.correspond.predictions import match_predictions, stack_observations


def test_claims_equal_match_predictions(rig_scene):
    """Shuffled noisy observations plus ghosts; predictions 0.3 mm off, one NaN, one far,
    one duplicated (two claims on one observation: counted): nearest index and claims
    equal match_predictions' wherever no observation is claimed twice."""
    ra, X, _, _ = rig_scene
    rng = np.random.default_rng(2)
    px = ra.project(X) + rng.normal(0, 0.05, (5, len(X), 2))
    obs = []
    for c in range(5):
        p = np.concatenate([px[c, rng.permutation(len(X))], rng.uniform(50, 2000, (4, 2))])
        obs.append(ra.undistort_camera(c, p))
    obs = stack_observations(obs)
    pred = np.vstack([X + rng.normal(0, 0.3, X.shape), [np.nan] * 3, X[0] + 500.0, X[3]])
    gate = np.full(len(pred), 3.0)
    nearest = np.empty((5, len(pred)), np.int64)
    ok = np.empty((5, len(pred)), bool)
    claims = np.empty(obs.shape[:2], np.int64)
    claim_nearest(ra.extrinsics, ra.focal_px, obs, pred, gate, nearest, ok, claims)
    want = match_predictions(ra, obs, pred, gate)
    single = claims[np.arange(5)[:, None], nearest] <= 1
    np.testing.assert_array_equal(ok[single], want.matched[single])
    np.testing.assert_array_equal(nearest[ok & single], want.index[ok & single])
    assert (claims > 1).any(axis=1).all()  # marker 3 and its duplicate, in every camera
    assert not ok[:, -3:-1].any()
