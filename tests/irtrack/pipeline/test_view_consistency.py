"""The n-view solve's view-consistency test, the tracker's blob flags and static masks."""

import numpy as np
import pytest

from irtrack.pipeline.masks import StaticMasks, masks_path
from irtrack.pipeline.tracker import Tracker
from irtrack.pipeline.view_consistency import ViewErrors
from irtrack.records.detections import FLAG_INCONSISTENT, FLAG_UNCLAIMED, Detections
from irtrack.records.errors import ConfigError
from irtrack.records.rig import RigArrays
from irtrack.triangulate.triangulation import triangulate_from
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import BASELINE_POSE, default_layout, marker_positions_world


@pytest.fixture(scope="module")
def scene():
    rig = default_rig()
    layout = default_layout()
    X = marker_positions_world(layout, np.zeros(layout.n_stations), BASELINE_POSE)
    return rig, RigArrays.from_rig(rig), layout, X


def _observe(ra, X, rng, noise_px=0.02):
    px = ra.project(X) + rng.normal(0, noise_px, (len(ra), len(X), 2))
    return px


def test_a_biased_view_is_dropped_and_the_point_restored(scene):
    """One camera's centroid of every marker off by 0.4 px (an LED a strut half hides): with
    the consistency test (0.12 px) that view is dropped for >= 95 % of the markers and the
    3-D RMS error is within 1.5x of the unbiased one; without it the error is > 3x."""
    _, ra, _, X = scene
    rng = np.random.default_rng(3)
    px = _observe(ra, X, rng)
    clean = triangulate_from(ra, ra.undistort(px), X, iterations=1)
    biased = px.copy()
    direction = rng.normal(size=(len(X), 2))
    biased[2] += 0.4 * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    nrm = ra.undistort(biased)
    off = triangulate_from(ra, nrm, X, iterations=1)
    on = triangulate_from(ra, nrm, X, iterations=1, consistency_px=0.12)

    def rms(t):
        return float(np.sqrt(np.mean(np.sum((t.points_world_mm - X) ** 2, axis=1))))

    assert (~on.used[2]).mean() >= 0.95 and on.used[[0, 1, 3, 4]].all()
    assert rms(on) < 1.5 * rms(clean)
    assert rms(off) > 3 * rms(clean)


def test_unbiased_views_are_kept_and_three_views_never_drop(scene):
    """With 0.02 px noise no view of 27 markers x 20 draws is dropped at 0.12 px; a point with
    three views keeps them all even when one is 1 px off (the test cannot tell which)."""
    _, ra, _, X = scene
    rng = np.random.default_rng(4)
    for _ in range(20):
        t = triangulate_from(ra, ra.undistort(_observe(ra, X, rng)), X, consistency_px=0.12)
        assert t.used.all()
    px = _observe(ra, X, rng)
    px[3:] = np.nan
    px[0] += 1.0
    t = triangulate_from(ra, ra.undistort(px), X, consistency_px=0.12)
    assert (t.n_views == 3).all()


def test_view_errors_follow_the_camera_noise():
    """The thresholds are max(floor, 6 x the running median view error): 0.12 px floor for a
    0.01 px camera, 0.6 px for a 0.1 px one; 0 (off) with floor 0."""
    v = ViewErrors(2, 0.12, 6.0)
    for _ in range(50):
        v.watch(np.array([[0.01] * 5, [0.1] * 5]), np.ones((2, 5), bool))
    np.testing.assert_allclose(v.thresholds_px(), [0.12, 0.6])
    assert not ViewErrors(2, 0.0, 6.0).thresholds_px().any()


def test_tracker_flags_unclaimed_and_inconsistent_blobs(scene):
    """A stray blob far from every marker comes back FLAG_UNCLAIMED; a marker's view biased
    by 0.5 px in camera 1, FLAG_INCONSISTENT (and the marker view_rejected)."""
    rig, ra, layout, X = scene
    rng = np.random.default_rng(5)
    tracker = Tracker(rig, layout)
    for k in range(3):
        px = _observe(ra, X, rng)
        px[1, 4, 0] += 0.5
        dets = []
        for c, cam in enumerate(rig):
            uv = np.vstack([px[c], [[100.0 + c, 120.0]]])
            n = len(uv)
            dets.append(Detections(cam.name, uv, np.full(n, 12.0), np.full(n, 150.0),
                                   np.ones(n), np.zeros(n, np.uint8)))
        res = tracker.process(dets, k / 250.0)
    out = res.detections
    for d in out:
        assert d.flags[-1] & FLAG_UNCLAIMED
    assert out[1].flags[4] & FLAG_INCONSISTENT
    assert not (out[0].flags[:-1] & (FLAG_INCONSISTENT | FLAG_UNCLAIMED)).any()
    assert res.flags[4] & 8  # MARKER_VIEW_REJECTED


def test_static_masks_build_save_load_keep(tmp_path):
    """A lamp and a hot pixel bright in every frame without the wing are masked (grown by
    3 px); a glint moving across the frames is not; masks survive save/load."""
    import cv2

    for cam in ("cam0", "cam1"):
        (tmp_path / "blank" / cam).mkdir(parents=True)
        for f in range(6):
            img = np.full((64, 80), 8, np.uint8)
            img[20:24, 30:34] = 250  # lamp
            img[50, 10] = 200  # hot pixel
            img[5, 5 + 10 * f] = 220  # glint, moving
            cv2.imwrite(str(tmp_path / "blank" / cam / f"{f:06d}.png"), img)
    masks = StaticMasks.build(tmp_path / "blank", ["cam0", "cam1"])
    m = masks.masks["cam0"]
    assert m[22, 32] and m[50, 10] and m[50, 13] and not m[50, 15]
    assert not m[5, 25]
    path = masks_path(tmp_path / "calibration.toml")
    assert path.name == "calibration.masks.npz"
    masks.save(path)
    again = StaticMasks.load(path)
    np.testing.assert_array_equal(again.masks["cam1"], masks.masks["cam1"])
    keep = again.keep("cam0", np.array([[32.2, 21.7], [60.0, 40.0]]))
    np.testing.assert_array_equal(keep, [False, True])
    with pytest.raises(ConfigError, match="no 100x100 mask"):
        again.check({"cam0": (100, 100)})
    (tmp_path / "junk.npz").write_text("junk")
    with pytest.raises(ConfigError, match="not a static-masks file"):
        StaticMasks.load(tmp_path / "junk.npz")


def test_two_biased_views_of_five_are_both_dropped(scene):
    """Cameras 1 and 3 both off by 0.6 px for every marker (an LED half hidden in two
    views): the largest consistent subset, the other three, is kept for >= 95 % of the
    markers (dropping the worst view first would keep a biased one) and the 3-D RMS error
    is within 2x of the unbiased one."""
    _, ra, _, X = scene
    rng = np.random.default_rng(8)
    px = _observe(ra, X, rng)
    clean = triangulate_from(ra, ra.undistort(px), X, iterations=1)
    for c in (1, 3):
        direction = rng.normal(size=(len(X), 2))
        px[c] += 0.6 * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    on = triangulate_from(ra, ra.undistort(px), X, iterations=1, consistency_px=0.12)
    kept = on.used[[0, 2, 4]].all(axis=0) & ~on.used[[1, 3]].any(axis=0)
    assert kept.mean() >= 0.95

    def rms(t):
        return float(np.sqrt(np.mean(np.sum((t.points_world_mm - X) ** 2, axis=1))))

    assert rms(on) < 2 * rms(clean)
