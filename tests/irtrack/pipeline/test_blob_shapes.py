"""The shape / flux test of a marker's blob (irtrack.pipeline.blob_shapes): a partly hidden
view of a marker that only 3 cameras see is left out and flagged, instead of biasing it."""

import numpy as np
import pytest

from irtrack.pipeline.blob_shapes import BlobShapes, partial_views
from irtrack.pipeline.tracker import Tracker, TrackerConfig
from irtrack.records.detections import FLAG_PARTIAL, Detections
from irtrack.records.marker_flags import MARKER_VIEW_REJECTED
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import WingMotion, default_layout, marker_positions_world

RATE_HZ = 250
HIDDEN = 5  # the marker cam1 sees partly hidden from set 20 on


def _run(shape_test: bool, seed: int = 3):
    """3 cameras, 0.02 px noise, area 12 px and roundness 0.95 for every blob but the
    hidden one (area 7, roundness 0.7, centroid 0.5 px off along u). Returns the hidden
    marker's RMS error over sets 25-60 [mm], its flags and cam1's flags of that blob."""
    rig = default_rig().subset(["cam0", "cam1", "cam2"])
    layout = default_layout()
    tracker = Tracker(rig, layout, TrackerConfig(blob_shape_test=shape_test))
    rng = np.random.default_rng(seed)
    err, marker_flags, blob_flags = [], [], []
    for k in range(60):
        t = k / RATE_HZ
        X = marker_positions_world(layout, 3.0 * np.sin(3.0 * t + np.arange(12)),
                                   WingMotion().pose_at(t))
        px = rig.project(X) + rng.normal(0.0, 0.02, (3, len(X), 2))
        area, roundness = np.full((3, len(X)), 12.0), np.full((3, len(X)), 0.95)
        if k >= 20:
            px[1, HIDDEN, 0] += 0.5
            area[1, HIDDEN], roundness[1, HIDDEN] = 7.0, 0.7
        dets = [Detections(c.name, px[i], area[i], np.full(len(X), 150.0), roundness[i],
                           np.zeros(len(X), np.uint8)) for i, c in enumerate(rig)]
        res = tracker.process(dets, t)
        if k >= 25:
            err.append(np.linalg.norm(res.points_world_mm[HIDDEN] - X[HIDDEN]))
            marker_flags.append(int(res.flags[HIDDEN]))
            blob_flags.append(int(res.detections[1].flags[HIDDEN]))
    return float(np.sqrt(np.mean(np.square(err)))), marker_flags, blob_flags


@pytest.mark.medium
def test_a_partly_hidden_view_of_a_three_view_marker_is_left_out():
    """With the test: the hidden view is flagged partial in every set, the marker
    view_rejected, and its 3-D error is that of its 2 good views (< 0.08 mm; measured
    0.049); without it the 0.5 px off view pulls the marker off (> 3x that; measured 0.256
    mm: with 3 views the view-consistency test cannot tell which one is off)."""
    rms_on, marker_on, blob_on = _run(True)
    rms_off, _, blob_off = _run(False)
    assert all(f & FLAG_PARTIAL for f in blob_on)
    assert not any(f & FLAG_PARTIAL for f in blob_off)
    assert all(f & MARKER_VIEW_REJECTED for f in marker_on)
    assert rms_on < 0.08 and rms_off > 3 * rms_on


def test_reference_follows_slow_changes_and_keeps_two_views():
    """A slow drift of the area (1 % per set) never trips the test; a view is left out only
    of a 3-view marker, which keeps the 2 others."""
    shapes = BlobShapes(2, 1)
    matched = np.ones((2, 1), bool)
    for k in range(60):
        a = np.array([[12.0 * 1.01 ** k], [12.0]])
        r = np.full((2, 1), 0.95)
        assert not shapes.odd(a, r, matched).any()
        shapes.update(a, r, matched)
    odd = np.array([[True], [False]])
    assert not partial_views(odd, matched).any()  # 1 view would remain
    assert partial_views(np.array([[True], [False], [False]]), np.ones((3, 1), bool)).any()
    # 4 views: the view-consistency test's to choose
    assert not partial_views(np.array([[True], [False], [False], [False]]),
                             np.ones((4, 1), bool)).any()
