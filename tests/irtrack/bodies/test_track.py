"""Tracking: identity through a swap-prone crossing and a full occlusion, a bent body
flagged, the pose covariance against the errors it claims."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from irtrack.bodies.track import BodyTracker
from synthetic_data.bodies import make_sets

FPS = 250.0


def crossing(seed, n_frames=120, gap_mm=30.0, noise_mm=0.03):
    """Twins (body_1, body_2: 4 markers in common) flying head on along x, passing with
    their origins gap_mm apart at the middle frame; during the 40 frames about the crossing
    each shows only the 4 shared markers (the one that tells them apart hidden), so there
    identification alone cannot say which is which. -> (frames of shuffled points, truth
    positions (n_frames, 2, 3), truth R (n_frames, 2, 3, 3), sets)."""
    rng = np.random.default_rng(seed)
    sets = make_sets(2, seed)
    r0 = Rotation.random(2, random_state=rng)
    w = rng.normal(size=(2, 3)) * 1.5  # rad/s
    frames, X, Rs = [], [], []
    for f in range(n_frames):
        t = (f - n_frames / 2) / FPS
        x = np.array([[400.0 * t, 0.0, gap_mm / 2], [-400.0 * t, 0.0, -gap_mm / 2]])
        R = (Rotation.from_rotvec(w * t) * r0).as_matrix()
        pts = []
        for b, s in enumerate(sets):
            p = s.body_mm @ R[b].T + x[b]
            if abs(f - n_frames / 2) < 20:
                p = p[:4]
            pts.append(p + rng.normal(0, noise_mm, p.shape))
        P = np.concatenate(pts)
        frames.append(P[rng.permutation(len(P))])
        X.append(x)
        Rs.append(R)
    return frames, np.array(X), np.array(Rs), sets


@pytest.mark.parametrize("seed", range(20, 26))
@pytest.mark.parametrize("gap_mm", [30.0, 90.0])
@pytest.mark.medium
def test_twins_crossing_keep_their_identity(seed, gap_mm):
    """Every frame each twin is tracked and its position is nearer its own truth than the
    other's (0 swaps); error <= 0.2 mm (noise 0.03 mm per axis, 4-5 markers; measured <= 0.12
    mm). 30 mm is about the closest two 45 mm bodies pass without their markers touching."""
    frames, X, _, sets = crossing(seed, gap_mm=gap_mm)
    tracker = BodyTracker(sets)
    for f, P in enumerate(frames):
        res = tracker.process(P, f / FPS)
        for b, pose in enumerate(res.bodies):
            assert pose.valid, (f, pose.name, pose.status)
            own = np.linalg.norm(pose.position_mm - X[f, b])
            other = np.linalg.norm(pose.position_mm - X[f, 1 - b])
            assert own < other and own < 0.2, (f, pose.name, own, other)


def test_identification_alone_would_swap_there():
    """The claim above is not free: identification with no prior, frame by frame, flags the
    crossing frames ambiguous (the twins' shared markers fit both sets)."""
    from irtrack.bodies.identify import SetIndex, identify

    frames, _, _, sets = crossing(21)
    index = SetIndex(sets)
    middle = [identify(P, index) for P in frames[50:70]]
    assert all(any(m.ambiguous_with for m in found) for found in middle)


@pytest.mark.medium
def test_full_occlusion_then_reacquired_on_the_first_frame_with_three_markers():
    """body_1 vanishes for 60 frames (0.24 s, longer than the coasting), then shows 3 markers:
    its pose comes back on that very frame, from the right markers."""
    frames, X, _, sets = crossing(22, gap_mm=200.0)
    rng = np.random.default_rng(0)
    tracker = BodyTracker(sets)
    for f, P in enumerate(frames):
        if 10 <= f < 70:
            P = P[np.linalg.norm(P[:, None] - X[f, 0], axis=-1).min(axis=1) > 60]
        if f == 70:  # only 3 of body_1's markers: drop the others near it
            near = np.linalg.norm(P - X[f, 0], axis=1) < 60
            keep = np.flatnonzero(near)[rng.permutation(near.sum())[:3]]
            P = np.concatenate([P[~near], P[keep]])
        res = tracker.process(P, f / FPS)
        pose = res.bodies[0]
        if 10 <= f < 70:
            assert not pose.valid
        if f == 70:
            assert pose.valid and pose.markers_used == 3, pose.status
            assert np.linalg.norm(pose.position_mm - X[f, 0]) < 0.3


@pytest.mark.medium
def test_a_bent_body_is_flagged_not_fitted():
    """From frame 40 to 90 one marker of body_1 sits 3 mm off (tolerance 1 mm): within
    misfit_frames (5) the body is flagged "misfit", its pose not given, as long as the marker
    stays off (longer than the coasting, 25 sets); back in place, the flag clears."""
    frames, X, R, sets = crossing(23, gap_mm=200.0)
    tracker = BodyTracker(sets)
    statuses = []
    for f, P in enumerate(frames):
        if 40 <= f < 90:
            bent = sets[0].body_mm[1] @ R[f, 0].T + X[f, 0]
            i = np.linalg.norm(P - bent, axis=1).argmin()
            P = P.copy()
            P[i] += 3.0 * R[f, 0][:, 0]
        statuses.append(tracker.process(P, f / FPS).bodies[0].status)
    assert set(statuses[:40]) == {"tracked"}
    assert statuses[45:90] == ["misfit"] * 45
    assert set(statuses[90:]) == {"tracked"}
    assert tracker.config.misfit_frames == 5


@pytest.mark.parametrize("n_markers", [3, 5])
@pytest.mark.medium
def test_pose_covariance_matches_the_errors(n_markers):
    """Over 400 frames of a still body (noise 0.05 mm per axis) the RMS position and rotation
    errors are within a factor 1.6 of the SDs the covariance gives (measured ratios
    0.8-1.2)."""
    rng = np.random.default_rng(n_markers)
    (s,) = make_sets(1, 9)
    R0 = Rotation.random(random_state=rng).as_matrix()
    x0 = np.array([10.0, -20.0, 30.0])
    tracker = BodyTracker([s])
    err_p, err_r, sd_p, sd_r = [], [], [], []
    for f in range(400):
        P = (s.body_mm @ R0.T + x0)[:n_markers] + rng.normal(0, 0.05, (n_markers, 3))
        b = tracker.process(P, f / FPS).bodies[0]
        err_p.append(np.sum((b.position_mm - x0) ** 2))
        err_r.append(Rotation.from_matrix(b.R_world_from_body @ R0.T).magnitude() ** 2)
        sd_p.append(np.trace(b.cov_position_mm2))
        sd_r.append(np.trace(b.cov_rotation_rad2))
    for e, v in ((err_p, sd_p), (err_r, sd_r)):
        ratio = np.sqrt(np.mean(e) / np.mean(v))
        assert 1 / 1.6 < ratio < 1.6, ratio
