"""Continuous calibration: a bumped camera re-estimated from the tracked markers alone."""

import numpy as np
import pytest

from irtrack.pipeline.tracker import Tracker
from irtrack.records.detections import Detections
from irtrack.track.recalibration import Recalibration, _pair
from synthetic_data.smartx_rig import bumped_rig, default_rig
from synthetic_data.wing import WingMotion, default_layout, marker_positions_world

RATE_HZ = 250


def positions(layout, k: int) -> np.ndarray:
    t = k / RATE_HZ
    return marker_positions_world(layout, 3.0 * np.sin(3.0 * t + np.arange(12)),
                                  WingMotion().pose_at(t))


def detections(rig, X, rng) -> list[Detections]:
    """Per camera: the projections + 0.02 px noise."""
    px = rig.project(X) + rng.normal(0.0, 0.02, (len(rig), len(X), 2))
    one = np.ones(len(X))
    return [Detections(cam.name, px[c], 12 * one, 150 * one, one, np.zeros(len(X), np.uint8))
            for c, cam in enumerate(rig)]


def _run(seconds: float, bump: dict, seed: int = 6):
    """Track seconds of frame sets; from 1 s the cameras of bump are turned (bumped_rig) while
    the tracker starts with the old calibration and recalibrates. Returns (recalibration,
    3-D RMS error [mm] over 0.5-1 s, over the last 0.5 s, time of the first change [s])."""
    rig, layout = default_rig(), default_layout()
    moved = bumped_rig(rig, bump)
    tracker = Tracker(rig, layout)
    recal = Recalibration(rig)
    rng = np.random.default_rng(seed)
    before, after = [], []
    n = int(seconds * RATE_HZ)
    for k in range(n):
        t = k / RATE_HZ
        X = positions(layout, k)
        res = tracker.process(detections(moved if t >= 1.0 else rig, X, rng), t)
        changes = recal.update(res)
        if changes:
            tracker.recalibrated(recal.rig)
        tracker.exclude_cameras(recal.moved)
        err = np.linalg.norm(res.points_world_mm - X, axis=1)
        if 0.5 <= t < 1.0:
            before.append(err)
        if k >= n - RATE_HZ // 2:
            after.append(err)
    first = recal.changes[0].time_s if recal.changes else None
    return recal, float(np.sqrt(np.mean(np.square(before)))), \
        float(np.sqrt(np.mean(np.square(after)))) if after else None, first


@pytest.mark.medium
def test_a_bumped_camera_is_re_estimated_within_2_s():
    """cam2 turned 0.5 deg about a tilted axis at 1 s: re-estimated within 2 s of the bump
    (measured ~1.2 s: 0.2 s to report it, 1 s of sightings), the turn found to 0.05 deg, and
    the 3-D RMS over the last 0.5 s within 1.2x of before the bump."""
    axis = np.array([0.3, 1.0, 0.2])
    recal, rms_before, rms_after, first = _run(3.5, {"cam2": (axis / np.linalg.norm(axis), 0.5)})
    assert len(recal.changes) == 1 and recal.changes[0].camera == "cam2"
    assert first - 1.0 <= 2.0
    assert abs(recal.changes[0].rotation_deg - 0.5) < 0.05
    assert rms_after <= 1.2 * rms_before
    assert not recal.moved


@pytest.mark.medium
def test_an_unmoved_camera_fails_the_acceptance_test():
    """Solved on 1 s of sightings of a camera that did not move, the new pose is refused
    (it is not better than the old one beyond noise)."""
    rig, layout = default_rig(), default_layout()
    recal = Recalibration(rig)
    rng = np.random.default_rng(2)
    pairs = []
    for k in range(250):
        X = positions(layout, k)
        det = detections(rig, X, rng)[1].uv_px
        pairs.append((k / RATE_HZ, *_pair(rig["cam1"], X, det, 60.0)))
    assert recal._solve("cam1", pairs, 1.0) is None
    assert recal.rig is rig
