"""Tracking-mode detection (irtrack.detect.windows): same centroids as the full frame, and
the fallback policy, on the renderer's frames and on hand-made blobs."""


import numpy as np
import pytest

from irtrack.detect.full_frame import detect_image
from irtrack.detect.levels import DetectorConfig, estimate_levels
from irtrack.detect.windows import (
    AMBIGUOUS,
    FOUND,
    LOST,
    NO_PREDICTION,
    WindowTracker,
    detect_windows,
)
from irtrack.records.detections import FLAG_MERGED
from irtrack.records.errors import FrameError, ShapeError

from ._blobs import blob_frame
from ._windows_numpy import detect_windows_numpy


@pytest.fixture(scope="module")
def rendered():
    from synthetic_data import wing
    from synthetic_data.renderer import Renderer
    from synthetic_data.smartx_rig import default_rig

    rig = default_rig()
    renderer = Renderer(rig, seed=21)
    layout = wing.default_layout()
    points = wing.marker_positions_world(layout, np.zeros(12), wing.BASELINE_POSE)
    images, truth = renderer.render_grayscale(3, points, wing.led_normals_world(layout))
    return rig, images, truth


def test_tracking_gives_the_full_frame_centroids(rendered):
    """5 cameras x 27 LEDs, predictions off by N(0, 1.2 px): every visible LED found
    and equal to the full-frame centroid to <= 1e-6 px (measured 0: same arithmetic
    from the same peak pixel)."""
    rig, images, truth = rendered
    levels = [estimate_levels(img) for img in images]
    full = [detect_image(img, cam, levels=lv)
            for img, cam, lv in zip(images, rig.names, levels, strict=True)]
    rng = np.random.default_rng(0)
    pred = truth.uv_px + rng.normal(0.0, 1.2, truth.uv_px.shape)
    pred[~truth.visible] = np.nan
    win = detect_windows(images, pred, levels)
    assert np.all(win.status[truth.visible] == FOUND)
    assert np.all(win.status[~truth.visible] == NO_PREDICTION)
    for c in range(len(images)):
        found = win.uv_px[c][truth.visible[c]]
        d = np.linalg.norm(found[:, None] - full[c].uv_px[None], axis=2)
        j = d.argmin(axis=1)
        assert d.min(axis=1).max() <= 1e-6
        np.testing.assert_array_equal(win.area_px[c][truth.visible[c]], full[c].area_px[j])
        np.testing.assert_array_equal(win.flags[c][truth.visible[c]], full[c].flags[j])
    dets = win.to_detections(rig.names)
    assert [len(d) for d in dets] == list(truth.visible.sum(axis=1))


def test_compiled_windows_match_the_numpy_twin(rendered):
    """detect_windows (compiled) against detect_windows_numpy on 5 rendered cameras and a
    hand-made frame (blobs at the corner and edge, a merged pair, empty sky, a prediction
    off the frame; predictions off by N(0, 2 px)): the same statuses, peaks, areas, peaks
    above background, flags and blobs per camera; centroids and roundness within 1e-9
    (measured <= 2.3e-13 px: the kernel sums in loops where numpy multiplies matrices)."""
    rig, images, truth = rendered
    rng = np.random.default_rng(4)
    pred = truth.uv_px + rng.normal(0.0, 2.0, truth.uv_px.shape)
    pred[~truth.visible] = np.nan
    uv = np.array([[2.4, 3.1], [100.0, 100.0], [104.0, 100.0], [60.2, 157.6], [157.5, 80.3]])
    hand = blob_frame((160, 160), uv, seed=5)
    hand_pred = np.array([[[3.0, 3.0], [101.0, 100.3], [103.0, 99.0], [60.0, 157.0],
                           [157.0, 80.0], [130.0, 40.0], [-3.0, 50.0], [np.nan, 1.0]]])
    for imgs, p in ((images, pred), ([hand], hand_pred)):
        lv = [estimate_levels(img) for img in imgs]
        a, b = detect_windows(imgs, p, lv), detect_windows_numpy(imgs, p, lv)
        np.testing.assert_array_equal(a.status, b.status)
        assert (a.status == FOUND).sum() >= 0.9 * np.isfinite(p[..., 0]).sum() - 4
        for name in ("peak_px", "area_px", "peak", "flags"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        np.testing.assert_allclose(a.uv_px, b.uv_px, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.roundness, b.roundness, rtol=0, atol=1e-9)
        names = rig.names[: len(imgs)]
        for da, db in zip(a.to_detections(names), b.to_detections(names), strict=True):
            assert len(da) == len(db)
    assert list(a.status[0]) == [FOUND, AMBIGUOUS, AMBIGUOUS, FOUND, FOUND, LOST,
                                 NO_PREDICTION, NO_PREDICTION]


def test_a_camera_without_a_frame_sees_nothing(rendered):
    """WindowTracker with camera 2's frame None: no blobs and no search there (not even
    its due refresh), the other cameras' windows exactly as with every frame given."""
    rig, images, truth = rendered
    tracker = WindowTracker(rig.names, full_frame_every=5)
    tracker.detect(images)
    pred = np.where(truth.visible[..., None], truth.uv_px + 0.6, np.nan)
    ref = tracker.detect(images, pred)
    tracker.n_sets -= 1
    n_full = tracker.n_full_frame
    step = tracker.detect(images[:2] + [None] + images[3:], pred)
    assert len(step.detections[2]) == 0 and not step.full_frame[2]
    assert np.all(step.status[2] == NO_PREDICTION) and np.isnan(step.uv_px[2]).all()
    assert tracker.n_full_frame - n_full == ref.full_frame.sum() - ref.full_frame[2]
    keep = [0, 1, 3, 4]
    np.testing.assert_array_equal(step.uv_px[keep], ref.uv_px[keep])
    for c in keep:
        np.testing.assert_array_equal(step.detections[c].uv_px, ref.detections[c].uv_px)


def test_lost_and_ambiguous_windows():
    """A prediction on empty sky is LOST; one on a merged pair is AMBIGUOUS; one on an
    isolated blob near the image corner is FOUND within 0.1 px."""
    uv = np.array([[40.3, 40.6], [100.0, 100.0], [102.4, 100.0], [2.4, 3.1]])
    img = blob_frame((160, 160), uv)
    lv = [estimate_levels(img)]
    pred = np.array([[[40.0, 41.0], [130.0, 40.0], [101.0, 100.3], [3.0, 3.0]]])
    win = detect_windows([img], pred, lv)
    assert list(win.status[0]) == [FOUND, LOST, AMBIGUOUS, FOUND]
    assert np.linalg.norm(win.uv_px[0, 0] - uv[0]) < 0.1
    assert np.linalg.norm(win.uv_px[0, 3] - uv[3]) < 0.1
    assert np.isnan(win.uv_px[0, 1]).all() and np.isnan(win.area_px[0, 2])


def test_tracker_falls_back_to_full_frame_and_refreshes():
    """WindowTracker: full frame first, windows next, full frame of the camera that
    lost a marker (which then finds it by gating), and the periodic refresh, staggered over
    the cameras (one camera per set)."""
    uv_a = np.array([[40.3, 40.6], [120.2, 60.1]])
    uv_b = np.array([[70.0, 90.0], [30.5, 130.2]])
    imgs = [blob_frame((160, 160), uv_a, seed=1), blob_frame((160, 160), uv_b, seed=2)]
    tracker = WindowTracker(["a", "b"], full_frame_every=5)
    first = tracker.detect(imgs)
    assert first.full_frame.all() and [len(d) for d in first.detections] == [2, 2]
    pred = np.stack([uv_a + 0.8, uv_b - 0.8])
    step = tracker.detect(imgs, pred)
    assert not step.full_frame.any() and np.all(step.status == FOUND)
    assert np.abs(step.uv_px - np.stack([uv_a, uv_b])).max() < 0.1
    # camera b's second marker predicted 7 px off: lost in its window, found by fallback
    pred_far = pred.copy()
    pred_far[1, 1] = uv_b[1] + [7.0, 0.0]
    step = tracker.detect(imgs, pred_far)
    assert list(step.full_frame) == [False, True] and step.status[1, 1] == LOST
    assert np.isnan(step.uv_px[1, 1]).all()  # 7 px > gate_px = 4: not assigned
    assert np.abs(step.uv_px[1, 0] - uv_b[0]).max() < 0.1
    tracker_wide = WindowTracker(["a", "b"], full_frame_every=100, gate_px=8.0)
    tracker_wide.detect(imgs)
    step = tracker_wide.detect(imgs, pred_far)
    assert np.linalg.norm(step.uv_px[1, 1] - uv_b[1]) < 0.1
    # periodic refresh of period 5: camera a at sets 0, 5, ..., camera b at sets 3, 8, ...
    refreshed = [list(tracker.detect(imgs, pred).full_frame) for _ in range(3)]  # sets 3-5
    assert refreshed == [[False, True], [False, False], [True, False]]
    assert tracker.n_sets == 6


def test_tracker_splits_a_merged_pair_through_the_fallback():
    """A window on two touching LEDs (3 sigma apart) is ambiguous; the full-frame
    fallback splits it and both predictions get their LED within 0.2 px."""
    uv = np.array([[60.0, 60.0], [64.5, 60.0]])
    img = blob_frame((120, 120), uv, seed=3)
    tracker = WindowTracker(["a"])
    tracker.detect([img])
    step = tracker.detect([img], uv[None] + 0.3)
    assert step.full_frame[0] and np.all(step.status[0] == AMBIGUOUS)
    assert np.all(step.detections[0].flags & FLAG_MERGED)
    assert np.abs(step.uv_px[0] - uv).max() < 0.2


def test_window_input_checks():
    img = blob_frame((64, 64), np.array([[30.0, 30.0]]))
    lv = [estimate_levels(img)]
    with pytest.raises(ShapeError, match=r"expected shape \(1, n_markers, 2\)"):
        detect_windows([img], np.zeros((2, 3, 2)), lv)
    with pytest.raises(ShapeError, match="levels"):
        detect_windows([img], np.zeros((1, 3, 2)), lv * 2)
    with pytest.raises(FrameError, match="uint8 or uint16"):
        detect_windows([img.astype(np.float32)], np.zeros((1, 1, 2)), lv)
    with pytest.raises(FrameError, match="expected 2 images"):
        WindowTracker(["a", "b"]).detect([img])
    out = detect_windows([img], np.full((1, 2, 2), np.nan), lv)
    assert np.all(out.status == NO_PREDICTION)
    out = detect_windows([img], np.array([[[-50.0, 10.0], [30.0, 30.0]]]), lv,
                         DetectorConfig())
    assert list(out.status[0]) == [NO_PREDICTION, FOUND]


@pytest.mark.medium
def test_tracking_a_moving_wing_over_frames(rendered):
    """12 frame sets at 250 FPS of a heaving (3 mm, 12 Hz) and pitching wing, the last
    frame's centroids as predictions: windows find every visible LED after the first
    full-frame search, with the full-frame centroids (<= 1e-6 px) and within 0.1 px of
    the truth; refresh every 5 sets, staggered: from set 1 on one camera per set."""
    from synthetic_data import wing
    from synthetic_data.renderer import Renderer

    rig, _, _ = rendered
    renderer = Renderer(rig, seed=22)
    layout = wing.default_layout()
    motion = wing.WingMotion(pitch_amplitude_deg=1.0, pitch_frequency_hz=2.0,
                             heave_amplitude_mm=3.0, heave_frequency_hz=12.0)
    tracker = WindowTracker(rig.names, full_frame_every=5)
    previous = None
    n_window_views = 0
    for frame in range(12):
        pose = motion.pose_at(frame / 250.0)
        points = wing.marker_positions_world(layout, np.zeros(12), pose)
        images, truth = renderer.render_grayscale(frame, points,
                                                  wing.led_normals_world(layout, pose))
        step = tracker.detect(images, previous)
        if previous is not None:
            visible = truth.visible & np.isfinite(previous[..., 0])
            assert np.all(np.isfinite(step.uv_px[visible]))
            assert np.abs(step.uv_px[visible] - truth.uv_px[visible]).max() < 0.1
            assert step.full_frame.sum() == 1  # this set's refresh, nothing lost
            for c in np.flatnonzero(~step.full_frame):
                n_window_views += 1
                assert np.all(step.status[c][visible[c]] == FOUND)
                full = detect_image(images[c], rig.names[c], levels=tracker.levels[c])
                d = np.linalg.norm(step.uv_px[c][visible[c]][:, None] - full.uv_px[None],
                                   axis=2).min(axis=1)
                assert d.max() <= 1e-6
        # predictions for the next set: this set's centroid per LED (truth-matched once)
        if previous is None:
            previous = np.full(truth.uv_px.shape, np.nan)
            for c, det in enumerate(step.detections):
                d = np.linalg.norm(truth.uv_px[c][:, None] - det.uv_px[None], axis=2)
                ok = truth.visible[c]
                previous[c, ok] = det.uv_px[d[ok].argmin(axis=1)]
        else:
            previous = np.where(np.isfinite(step.uv_px), step.uv_px, previous)
    n = len(rig.names)
    assert n_window_views == 11 * (n - 1) and tracker.n_full_frame == n + 11
