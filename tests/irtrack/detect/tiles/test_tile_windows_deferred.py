"""The refresh's levels left to ObjectWindowTracker.finish_set (off a set's latency): the
same detections whether the caller runs it after each set or leaves it to the next step."""

import numpy as np
import pytest

from irtrack.detect.levels import DetectorConfig
from irtrack.detect.object_frame import object_frame_levels
from irtrack.detect.tiles.tile_windows import ObjectWindowTracker


@pytest.fixture(scope="module")
def frame_sets():
    """Eight frame sets of the morphing wing (object mode, guard ring) and their
    predictions: the true pixels of the visible LEDs."""
    from synthetic_data import wing
    from synthetic_data.renderer import Renderer
    from synthetic_data.sensor_model import SensorModel
    from synthetic_data.smartx_rig import default_rig

    rig = default_rig()
    layout = wing.default_layout()
    renderer = Renderer(rig, SensorModel(object_guard_ring=True), seed=21)
    motion = wing.WingMotion(0.3, 0.7, 0.4, 11.0)
    sets = []
    for f in range(8):
        t = f / 250.0
        pose = motion.pose_at(t)
        points = wing.marker_positions_world(layout, 4.0 * np.sin(3.0 * t + np.arange(12)), pose)
        frames, truth = renderer.render_object(f, points, wing.led_normals_world(layout, pose))
        sets.append((frames, np.where(truth.visible[:, :, None], truth.uv_px, np.nan)))
    return list(rig.names), sets


def test_finish_set_or_not_gives_the_same_detections(frame_sets):
    """Refresh period 3 over 8 sets (one or two cameras a set, each refreshed at least
    once, none searched after acquisition): a tracker whose caller runs finish_set after
    every set and one whose caller never does give the same centroids, statuses and
    levels, bit for bit; the refreshed camera's levels wait in pending_levels until
    finish_set, which then holds object_frame_levels of that set's frame."""
    names, sets = frame_sets
    eager = ObjectWindowTracker(names, DetectorConfig(), full_frame_every=3)
    lazy = ObjectWindowTracker(names, DetectorConfig(), full_frame_every=3)
    pending = []
    for k, (frames, pred) in enumerate(sets):
        a = eager.step(frames, None if k == 0 else pred)
        b = lazy.step(frames, None if k == 0 else pred)
        pending.append(eager.pending_levels)
        before = {c: eager.levels[c] for c in eager.pending_levels}
        eager.finish_set()
        for c, old in before.items():
            assert eager.levels[c] is not old
            assert eager.levels[c] == object_frame_levels(frames[c], DetectorConfig())
        for da, db in zip(a.detections(), b.detections(), strict=True):
            assert np.array_equal(da.uv_px, db.uv_px) and np.array_equal(da.flags, db.flags)
        if k:
            assert np.array_equal(a.windows.status, b.windows.status)
    lazy.finish_set()
    assert eager.levels == lazy.levels
    assert eager.n_refresh == lazy.n_refresh >= len(names)
    assert eager.n_full_frame == lazy.n_full_frame == len(names)  # acquisition only
    assert sum(len(p) for p in pending) == eager.n_refresh and not eager.pending_levels
