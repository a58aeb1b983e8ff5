"""Tracking windows read from object-mode tiles (irtrack.detect.tiles.tile_windows): the same
centroids as the full object-frame search, statuses, the fallback policy, and the Tracker
default."""

import numpy as np
import pytest

from irtrack.detect.levels import DetectorConfig
from irtrack.detect.object_frame import detect_object_frame, object_frame_levels
from irtrack.detect.tiles.tile_windows import ObjectWindowTracker, detect_tile_windows
from irtrack.detect.windows import AMBIGUOUS, FOUND, LOST, NO_PREDICTION
from irtrack.records.errors import ConfigError, ShapeError
from irtrack.records.frames import ObjectFrame


@pytest.fixture(scope="module")
def scene():
    from synthetic_data import wing
    from synthetic_data.renderer import Renderer
    from synthetic_data.sensor_model import SensorModel
    from synthetic_data.smartx_rig import default_rig

    rig = default_rig()
    layout = wing.default_layout()
    renderer = Renderer(rig, SensorModel(object_guard_ring=True), seed=21)
    motion = wing.WingMotion(0.3, 0.7, 0.4, 11.0)
    return rig, layout, renderer, motion


@pytest.fixture(scope="module")
def bare_scene(scene):
    """The scene's renderer without the guard ring: only the lit tiles are sent."""
    from synthetic_data.renderer import Renderer
    from synthetic_data.sensor_model import SensorModel

    rig, layout, _, motion = scene
    return rig, layout, Renderer(rig, SensorModel(object_guard_ring=False), seed=21), motion


def _frame_set(scene, f, grayscale=False):
    from synthetic_data import wing

    rig, layout, renderer, motion = scene
    t = f / 250.0
    z = 4.0 * np.sin(3.0 * t + np.arange(12))
    pose = motion.pose_at(t)
    points = wing.marker_positions_world(layout, z, pose)
    render = renderer.render_grayscale if grayscale else renderer.render_object
    frames, truth = render(f, points, wing.led_normals_world(layout, pose))
    return frames, truth, z, points


@pytest.mark.medium
def test_guard_ring_windows_give_the_whole_frame_centroids(scene):
    """With the guard ring every window lies in sent pixels: the tile windows equal the
    whole-frame windows (irtrack.detect.windows.detect_windows on render_grayscale's images)
    in status and centroid to <= 1e-6 px (measured 1.1e-13 px), without imputation
    rounds too (so none are needed); 404 of 405 visible LEDs found, RMS vs truth 0.0186
    px (measured)."""
    from irtrack.detect.levels import estimate_levels
    from irtrack.detect.windows import detect_windows

    rng = np.random.default_rng(1)
    errs, n_found = [], 0
    no_impute = DetectorConfig(object_impute_rounds=0)
    for f in (0, 5, 9):
        frames, truth, _, _ = _frame_set(scene, f)
        images, _, _, _ = _frame_set(scene, f, grayscale=True)
        levels = [estimate_levels(img) for img in images]
        pred = truth.uv_px + rng.normal(0.0, 1.2, truth.uv_px.shape)
        whole = detect_windows(images, pred, levels, search_radius_px=4)
        for cfg in (None, no_impute):
            win = detect_tile_windows(frames, pred, levels, cfg, search_radius_px=4)
            np.testing.assert_array_equal(win.status, whole.status)
            np.testing.assert_allclose(win.uv_px, whole.uv_px, rtol=0, atol=1e-6)
        found = win.status == FOUND
        n_found += found.sum()
        errs.append(np.linalg.norm(win.uv_px[found] - truth.uv_px[found], axis=1))
    assert n_found >= 400
    rms = float(np.sqrt(np.mean(np.square(np.concatenate(errs)))))
    assert 0.01 < rms <= 0.025


@pytest.mark.medium
def test_tile_windows_give_the_full_search_centroids(bare_scene):
    """Without the guard ring (unsent rims imputed from the blob models):
    5 cameras x 27 LEDs x 3 frames, predictions off by N(0, 1.2 px): >= 99 % of the
    visible LEDs found (measured 404 of 405; the other AMBIGUOUS, never LOST), centroids
    equal to detect_object_frame's (imputation included) to <= 1e-6 px (measured 2.5e-13
    px), RMS vs truth at the Cramer-Rao level (measured 0.0189 px; 0.0305 without the
    imputation of unsent tiles, so 0.025 fails a kernel that skips it)."""
    rng = np.random.default_rng(0)
    diffs, errs, n_found, n_visible = [], [], [], []
    for f in (0, 5, 9):
        frames, truth, _, _ = _frame_set(bare_scene, f)
        levels = [object_frame_levels(fr) for fr in frames]
        pred = truth.uv_px + rng.normal(0.0, 1.2, truth.uv_px.shape)
        win = detect_tile_windows(frames, pred, levels, search_radius_px=4)
        seen = win.status[truth.visible]
        assert np.all((seen == FOUND) | (seen == AMBIGUOUS))
        n_found.append((seen == FOUND).sum())
        n_visible.append(truth.visible.sum())
        for c, fr in enumerate(frames):
            full = detect_object_frame(fr, None, levels[c])
            for m in np.flatnonzero(win.status[c] == FOUND):
                d = np.linalg.norm(full.uv_px - win.uv_px[c, m], axis=1)
                diffs.append(d.min())
                errs.append(np.linalg.norm(win.uv_px[c, m] - truth.uv_px[c, m]))
        found = win.status == FOUND
        assert np.all(np.isnan(win.uv_px[~found]))
    assert sum(n_found) >= 0.99 * sum(n_visible)
    assert len(diffs) >= 300
    assert max(diffs) <= 1e-6
    assert np.sqrt(np.mean(np.square(errs))) <= 0.025


def test_threads_give_the_same_detections(bare_scene):
    """The windows and blobs split over 2 threads (numba prange) give the serial results
    bit for bit: statuses, centroids and every other column, 3 frame sets without the
    guard ring (imputation passes too) and predictions off by N(0, 1.2 px)."""
    rng = np.random.default_rng(7)
    for f in (0, 4, 8):
        frames, truth, _, _ = _frame_set(bare_scene, f)
        levels = [object_frame_levels(fr) for fr in frames]
        pred = truth.uv_px + rng.normal(0.0, 1.2, truth.uv_px.shape)
        one = detect_tile_windows(frames, pred, levels)
        two = detect_tile_windows(frames, pred, levels, threads=2)
        for name in ("uv_px", "area_px", "peak", "roundness", "flags", "status", "peak_px",
                     "first"):
            np.testing.assert_array_equal(getattr(two, name), getattr(one, name))
        assert (one.status == FOUND).sum() >= 130


def test_warm_start_as_accurate_as_the_cold_passes(bare_scene):
    """16 consecutive sets of the moving wing without the guard ring, predictions off by
    N(0, 0.3 px) (independently each set: the warm start does not use their motion):
    windows started from the last set's blob models (one pass) against cold windows
    (object_impute_rounds + 1 = 3 passes): the same blobs found, centroids within 0.04 px
    of the cold ones (measured 0.024 px: the cold passes are not converged either, a fourth
    moves them up to 0.014 px), RMS vs truth within 2 % (measured 0.0187 vs 0.0189 px; the
    full search's is the cold one)."""
    rig = bare_scene[0]
    rng = np.random.default_rng(4)
    warm = ObjectWindowTracker(list(rig.names), DetectorConfig(), full_frame_every=1000)
    cold = ObjectWindowTracker(list(rig.names), DetectorConfig(), full_frame_every=1000,
                               warm_start=False)
    errs, worst = {True: [], False: []}, []
    for f in range(16):
        frames, truth, _, _ = _frame_set(bare_scene, f)
        pred = None if f == 0 else truth.uv_px + rng.normal(0.0, 0.3, truth.uv_px.shape)
        a, b = warm.step(frames, pred), cold.step(frames, pred)
        if f < 2:  # acquisition, then the first windows (no model yet)
            continue
        found = a.windows.status == FOUND
        np.testing.assert_array_equal(found, b.windows.status == FOUND)
        worst.append(np.abs(a.windows.uv_px[found] - b.windows.uv_px[found]).max())
        for w, step in ((True, a), (False, b)):
            errs[w].append(np.linalg.norm(step.windows.uv_px[found] - truth.uv_px[found], axis=1))
    rms = {w: np.sqrt(np.mean(np.square(np.concatenate(e)))) for w, e in errs.items()}
    assert max(worst) < 0.04
    assert rms[True] <= 1.02 * rms[False]


def test_statuses_and_shared_blob(scene):
    """NaN / off-sensor prediction -> NO_PREDICTION; empty sky -> LOST; two predictions on
    one blob -> one detection; a merged pair of LEDs -> AMBIGUOUS."""
    frames, truth, _, _ = _frame_set(scene, 0)
    levels = [object_frame_levels(fr) for fr in frames]
    m0 = int(np.flatnonzero(truth.visible[0])[0])
    pred = np.full((5, 4, 2), np.nan)
    pred[0, 0] = truth.uv_px[0, m0]
    pred[0, 1] = truth.uv_px[0, m0] + 0.8  # the same blob
    pred[0, 2] = (5.0, 5.0)  # nothing there
    pred[0, 3] = (-10.0, 30.0)  # off the sensor
    win = detect_tile_windows(frames, pred, levels)
    assert list(win.status[0]) == [FOUND, FOUND, LOST, NO_PREDICTION]
    assert np.all(win.status[1:] == NO_PREDICTION)
    assert len(win.to_detections([fr.camera for fr in frames])[0]) == 1
    # two LEDs 2.5 px apart in one tile set (hand-made frame)
    tile = 8
    yy, xx = np.mgrid[0:32, 0:32]
    img = 8.0 + sum(150.0 * np.exp(-((xx - u) ** 2 + (yy - 15.3) ** 2) / (2 * 1.4**2))
                    for u in (14.0, 16.5))
    img = np.rint(img).astype(np.uint8)
    blocks = img.reshape(4, tile, 4, tile).transpose(0, 2, 1, 3).reshape(16, tile, tile)
    origins = np.stack(np.meshgrid(np.arange(4) * tile, np.arange(4) * tile), -1).reshape(-1, 2)
    fr = ObjectFrame("c", (64, 64), tile, origins, blocks, 8.0)
    lv = object_frame_levels(fr)
    win = detect_tile_windows([fr], np.array([[[15.0, 15.0]]]), [lv])
    assert win.status[0, 0] == AMBIGUOUS


def test_input_checks(scene):
    frames, _, _, _ = _frame_set(scene, 0)
    levels = [object_frame_levels(fr) for fr in frames]
    with pytest.raises(ShapeError, match=r"expected shape \(5, n_markers, 2\)"):
        detect_tile_windows(frames, np.zeros((4, 27, 2)), levels)
    with pytest.raises(ShapeError, match="levels: expected 5"):
        detect_tile_windows(frames, np.zeros((5, 27, 2)), levels[:2])
    with pytest.raises(ShapeError, match="search_radius_px"):
        detect_tile_windows(frames, np.zeros((5, 27, 2)), levels, search_radius_px=0)
    with pytest.raises(ConfigError, match="threads = 0"):
        detect_tile_windows(frames, np.zeros((5, 27, 2)), levels, threads=0)
    with pytest.raises(ShapeError, match="full_frame_every"):
        ObjectWindowTracker(["a"], full_frame_every=0)


def test_tracker_policy_full_search_windows_fallback_refresh(scene):
    """Set 0 (no predictions): full search of all 5 cameras; then windows only (no full
    search) while every seen marker is found; a marker seen before and hidden in one
    camera -> full search of that camera only; the periodic refresh visits each camera
    once per period, one camera per set (staggered), and searches only a camera whose
    tiles hold light no window explains."""
    rig = scene[0]
    tracker = ObjectWindowTracker(list(rig.names), DetectorConfig(), full_frame_every=100)
    frames, truth, _, _ = _frame_set(scene, 0)
    tracker.detect(frames, None)
    assert tracker.n_full_frame == 5
    for f in (1, 2):
        frames, truth, _, _ = _frame_set(scene, f)
        pred = np.where(truth.visible[:, :, None], truth.uv_px, np.nan)
        dets = tracker.detect(frames, pred)
        assert tracker.n_full_frame == 5
        assert [len(d) for d in dets] == list(truth.visible.sum(axis=1))
    frames, truth, _, _ = _frame_set(scene, 3)
    pred = np.where(truth.visible[:, :, None], truth.uv_px, np.nan)
    m = int(np.flatnonzero(truth.visible[2])[0])
    fr = frames[2]
    u, v = np.rint(truth.uv_px[2, m]).astype(int)
    keep = np.abs(fr.origins_px - [u, v]).max(axis=1) > 24  # hide the LED's tiles
    frames[2] = ObjectFrame(fr.camera, fr.size_px, fr.tile_px, fr.origins_px[keep],
                            fr.tiles[keep], fr.background_dn)
    dets = tracker.detect(frames, pred)
    assert tracker.n_full_frame == 6  # camera 2 only
    assert len(dets[2]) == truth.visible[2].sum() - 1
    frames, truth, _, _ = _frame_set(scene, 4)
    pred = np.where(truth.visible[:, :, None], truth.uv_px, np.nan)
    tracker.detect(frames, pred)
    assert tracker.n_full_frame == 6  # not seen last set: no fallback for it now
    # staggered refresh: period 5, 10 sets -> each camera twice, one camera per set; every
    # blob explained by a window, so no full search
    stagger = ObjectWindowTracker(list(rig.names), DetectorConfig(), full_frame_every=5)
    stagger.detect(frames, None)
    counts = []
    for _ in range(10):
        before = stagger.n_refresh
        stagger.detect(frames, pred)
        counts.append(stagger.n_refresh - before)
    assert counts == [1] * 10 and stagger.n_full_frame == 5
    # a blob no prediction expects (a new marker, a stray) is light no window explains:
    # the camera's next refresh searches it, once, and finds it
    m = int(np.flatnonzero(truth.visible[1])[0])
    blind = pred.copy()
    blind[1, m] = np.nan
    searched, found = [], []
    for _ in range(5):
        before = stagger.n_full_frame
        dets = stagger.detect(frames, blind)
        searched.append(stagger.n_full_frame - before)
        found.append(np.linalg.norm(dets[1].uv_px - truth.uv_px[1, m], axis=1).min() < 0.1)
    assert searched.count(1) == 1 and sum(searched) == 1 and found == searched


@pytest.mark.slow
def test_tracker_default_matches_the_full_search_every_set(scene):
    """30 frame sets of the morphing wing through Tracker: the default (tile windows) and
    object_frames='tiles' (full search every set) give the same z to <= 1e-3 mm (measured
    1.1e-4 mm: tracking keeps the threshold of the last full search, 'tiles' re-estimates
    it every set; with the same levels the centroids agree to 1e-12 px, test above), z RMS
    vs truth <= 0.03 mm (measured 0.014 mm), and no full search after acquisition."""
    from irtrack.pipeline.tracker import Tracker, TrackerConfig

    rig, layout, _, _ = scene
    fast = Tracker(rig, layout)
    slow = Tracker(rig, layout, TrackerConfig(object_frames="tiles"))
    dz, errs = [], []
    for f in range(30):
        frames, _, z, _ = _frame_set(scene, f)
        a = fast.process(frames, f / 250.0)
        b = slow.process(frames, f / 250.0)
        dz.append(np.abs(a.z_mm - b.z_mm).max())
        errs.append(a.z_mm - z)
    assert max(dz) <= 1e-3
    assert np.sqrt(np.mean(np.square(errs))) <= 0.03
    # acquisition (5 cameras), then windows; staggered refreshes (period 125): cam4 at
    # set 25, whose tiles hold no light its windows do not explain; no fallback
    assert fast.inputs.tile_windows.n_full_frame == 5
    assert fast.inputs.tile_windows.n_refresh == 1


def test_a_camera_whose_blobs_left_their_predictions_is_searched_every_set(scene):
    """Predictions 17 px off in camera 2 (what a camera turned 0.5 deg sees against its old
    calibration): its windows lose every marker, its full search finds them all far from the
    predictions, and it stays astray, searched whole every set (its blobs delivered every set,
    not once per refresh), until the predictions agree again; the other cameras stay on
    windows."""
    rig = scene[0]
    tracker = ObjectWindowTracker(list(rig.names), DetectorConfig(), full_frame_every=100)
    frames, truth, _, _ = _frame_set(scene, 0)
    tracker.detect(frames, None)
    counts, delivered = [], []
    for f in range(1, 8):
        frames, truth, _, _ = _frame_set(scene, f)
        pred = np.where(truth.visible[:, :, None], truth.uv_px, np.nan)
        if 2 <= f < 6:
            pred[2] += [12.0, 12.0]
        before = tracker.n_full_frame
        dets = tracker.detect(frames, pred)
        counts.append(tracker.n_full_frame - before)
        delivered.append(len(dets[2]) == truth.visible[2].sum())
        assert (2 in tracker.astray) == (2 <= f < 6)
    assert counts == [0, 1, 1, 1, 1, 1, 0] and all(delivered)


def test_predictions_off_in_most_cameras_make_no_camera_astray(scene):
    """Predictions 17 px off in 3 of the 5 cameras (the predictions are wrong, not the
    cameras, e.g. after a jump of the wing): no camera stays astray (measured in the closed
    loop: all five astray for 67 sets otherwise, their full-search centroids raising the
    nominal run's RMS 0.236 -> 0.271 mm)."""
    rig = scene[0]
    tracker = ObjectWindowTracker(list(rig.names), DetectorConfig(), full_frame_every=100)
    frames, truth, _, _ = _frame_set(scene, 0)
    tracker.detect(frames, None)
    for f in range(1, 5):
        frames, truth, _, _ = _frame_set(scene, f)
        pred = np.where(truth.visible[:, :, None], truth.uv_px, np.nan)
        if f >= 2:
            pred[:3] += [12.0, 12.0]
        tracker.detect(frames, pred)
        assert not tracker.astray
