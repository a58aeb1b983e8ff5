"""Continuous calibration on rendered frames: the default rig's object-mode frames (the
renderer's tiles, detected by irtrack), a camera turned 0.5 deg mid-sequence
(Renderer.move_cameras, as irtrack-synth --bump draws it), and 1 min of an unmoved rig.

The whole-frame PNG route (irtrack-synth --bump, then irtrack-track --recalibrate) is
benchmarks/bumped_camera.py; 15 000 whole 2048 x 2048 frames are too slow to render for a
test, object-mode frames are the same pixels where the LEDs are."""

import numpy as np
import pytest

from irtrack.pipeline.tracker import Tracker
from irtrack.track.recalibration import Recalibration
from synthetic_data.renderer import Renderer
from synthetic_data.smartx_rig import bumped_camera, default_rig
from synthetic_data.wing import WingMotion, default_layout, marker_positions_world

RATE_HZ = 250


def _run(seconds: float, bump_s: float | None, seed: int):
    """Track `seconds` of rendered sets; from bump_s cam2 is turned 0.5 deg (the tracker keeps
    the old calibration and recalibrates). Returns (recalibration, 3-D RMS over the 0.5 s
    before the bump, over the last 0.5 s)."""
    rig, layout = default_rig(), default_layout()
    renderer = Renderer(rig, seed=seed)
    tracker = Tracker(rig, layout)
    recal = Recalibration(rig)
    before, after = [], []
    n = int(seconds * RATE_HZ)
    for k in range(n):
        t = k / RATE_HZ
        if bump_s is not None and k == int(bump_s * RATE_HZ):
            renderer.move_cameras(bumped_camera(rig, "cam2", 0.5))
        X = marker_positions_world(layout, 3.0 * np.sin(3.0 * t + np.arange(12)),
                                   WingMotion().pose_at(t))
        frames, _ = renderer.render_object(k, X)
        res = tracker.process(frames, t)
        if recal.update(res):
            tracker.recalibrated(recal.rig)
        tracker.exclude_cameras(recal.moved)
        err = np.linalg.norm(res.points_world_mm - X, axis=1)
        if bump_s is not None and bump_s - 0.5 <= t < bump_s:
            before.append(err)
        if k >= n - RATE_HZ // 2:
            after.append(err)
    return recal, _rms(before), _rms(after)


def _rms(errors: list) -> float:
    return float(np.sqrt(np.nanmean(np.square(errors)))) if errors else float("nan")


@pytest.mark.slow
def test_a_camera_bumped_on_rendered_frames_is_re_estimated_within_2_s():
    """cam2 turned 0.5 deg at 1 s: reported, its whole tiles searched every set while its blobs
    are astray (ObjectWindowTracker.astray), one change within 2 s of the bump (measured:
    reported 0.096 s, re-estimated 1.096 s after it, 0.5002 deg), the turn found to 0.05 deg,
    and the 3-D RMS over the last 0.5 s within 1.2x of the 0.5 s before the bump (measured
    0.0195 -> 0.0193 mm)."""
    recal, rms_before, rms_after = _run(3.5, 1.0, seed=11)
    assert [c.camera for c in recal.changes] == ["cam2"]
    assert recal.changes[0].time_s - 1.0 <= 2.0
    assert abs(recal.changes[0].rotation_deg - 0.5) < 0.05
    assert rms_after <= 1.2 * rms_before
    assert not recal.moved


@pytest.mark.slow
def test_a_minute_of_an_unmoved_rig_on_rendered_frames_makes_no_change():
    """60 s (15 000 sets) of rendered frames of an unmoved rig: no camera reported, no change
    (measured: none, ~40 s)."""
    recal, _, _ = _run(60.0, None, seed=12)
    assert not recal.changes and not recal.health.events
