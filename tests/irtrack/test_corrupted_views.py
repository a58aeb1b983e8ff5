"""Corrupted views through the tracker: a ghost beside a marker's projection, and a camera
bumped after its calibration. Each test would fail with its defence switched off (the bad-view
rejection, the correspondence tolerances, the camera-health monitor); each also runs the
defence switched off and shows the damage, so that the scenario provably bites.

Detections are the true rig's projections plus 0.02 px of seeded noise (no images), so the tests
are fast; 60 frame sets a second (the closed loop's newest-frame host).
"""

import numpy as np
import pytest

from irtrack.correspond.search import CorrespondConfig
from irtrack.pipeline.tracker import Tracker, TrackerConfig
from irtrack.records.detections import Detections
from irtrack.records.marker_flags import MARKER_VIEW_REJECTED
from irtrack.track.camera_health import CameraHealth, set_residuals_px
from synthetic_data.smartx_rig import bumped_rig, default_rig
from synthetic_data.wing import WingMotion, default_layout, marker_positions_world

RATE_HZ = 60.0
MARKER = "te04"  # a controlled station's trailing-edge LED


@pytest.fixture(scope="module")
def scene():
    rig, layout = default_rig(), default_layout()
    return rig, layout, layout.index(MARKER)


def positions(layout, k: int) -> np.ndarray:
    t = k / RATE_HZ
    z = 3.0 * np.sin(3.0 * t + np.arange(12))
    return marker_positions_world(layout, z, WingMotion().pose_at(t))


def detections(rig, X, rng, hide=None, extra=None) -> list[Detections]:
    """Per camera: projections + 0.02 px noise; hide = (camera, marker) not seen; extra =
    {camera: (k, 2) more blobs [px]}."""
    px = rig.project(X) + rng.normal(0.0, 0.02, (len(rig), len(X), 2))
    out = []
    for c, cam in enumerate(rig):
        keep = np.ones(len(X), bool)
        if hide is not None and hide[0] == c:
            keep[hide[1]] = False
        p = px[c, keep]
        if extra and c in extra:
            p = np.concatenate([p, extra[c]])
        one = np.ones(len(p))
        out.append(Detections(cam.name, p, one, one, one, np.zeros(len(p), np.uint8)))
    return out


def ghost_beside(rig, X, camera: int, marker: int, offset_px) -> np.ndarray:
    return rig.project(X[marker][None])[camera] + np.asarray(offset_px, float)[None]


def _track_with_ghost(scene, config: TrackerConfig, offset_px, acquire: bool):
    """Track 30 sets; from set 10 camera 1 misses MARKER and shows a ghost offset_px from its
    projection instead (acquire: the tracker is reset at set 10, so the ghost meets the
    acquisition search). Returns the 3-D error of MARKER [mm] and its flags, per set from 10."""
    rig, layout, i = scene
    rng = np.random.default_rng(3)
    tracker = Tracker(rig, layout, config)
    errors, flags = [], []
    for k in range(30):
        X = positions(layout, k)
        if k < 10:
            res = tracker.process(detections(rig, X, rng), k / RATE_HZ)
            continue
        if acquire and k == 10:
            tracker.reset()
        ghost = ghost_beside(rig, X, 1, i, offset_px)
        res = tracker.process(detections(rig, X, rng, hide=(1, i), extra={1: ghost}),
                              k / RATE_HZ)
        errors.append(np.linalg.norm(res.points_world_mm[i] - X[i]))
        flags.append(res.flags[i])
    return np.array(errors), np.array(flags)


@pytest.mark.medium
def test_a_ghost_beside_a_markers_projection_is_rejected_while_tracking(scene):
    """Camera 1 misses te04 and shows a ghost 2.5 px from its projection, inside the 3 px
    tracking gate, so the ghost is claimed. The DLT's bad-view rejection (the calibration's
    tolerance, 1.4 px here) drops it: te04 stays within 0.05 mm of the truth (measured 0.034 mm
    at most, as without the ghost) and is flagged VIEW_REJECTED. The view-consistency test
    alone (max_view_error_px 1e9) drops it too (the ghost's view is ~2.5 px off the point the
    other four give): within 0.05 mm. With both off (consistency_px 0), or at the former 2 px
    (the ghost pulls its own view's error down to ~2 px), te04 is 0.93 mm off."""
    err, flags = _track_with_ghost(scene, TrackerConfig(), (2.5, 0.0), acquire=False)
    assert err.max() < 0.05
    assert (flags & MARKER_VIEW_REJECTED).all()
    err_loo, flags_loo = _track_with_ghost(scene, TrackerConfig(max_view_error_px=1e9),
                                           (2.5, 0.0), acquire=False)
    assert err_loo.max() < 0.05 and (flags_loo & MARKER_VIEW_REJECTED).all()
    err_off, _ = _track_with_ghost(scene, TrackerConfig(max_view_error_px=1e9, consistency_px=0),
                                   (2.5, 0.0), acquire=False)
    assert err_off.min() > 0.3


def test_a_ghost_beside_a_markers_projection_is_refused_at_acquisition(scene):
    """The same ghost at 6 px, met by the acquisition search (the tracker reset): the
    correspondence tolerances (1.4 px from the calibration) refuse it as a supporting view,
    te04 is found from the four other cameras within 0.05 mm (measured 0.034 mm at most). With
    the tolerances widened 25-fold the ghost joins the point, and the view-consistency test
    drops it again (within 0.05 mm); with that test off too it pulls te04 2.2 mm off."""
    rig, layout, _ = scene
    base = CorrespondConfig.from_calibration(rig.metadata)
    err, _ = _track_with_ghost(scene, TrackerConfig(correspond=base), (6.0, 0.0), acquire=True)
    assert err.max() < 0.05
    wide = CorrespondConfig(epipolar_tol_px=25 * base.epipolar_tol_px,
                            reproj_tol_px=25 * base.reproj_tol_px)
    err_loo, _ = _track_with_ghost(scene, TrackerConfig(correspond=wide), (6.0, 0.0),
                                   acquire=True)
    assert err_loo.max() < 0.05
    err_off, _ = _track_with_ghost(scene, TrackerConfig(correspond=wide, consistency_px=0),
                                   (6.0, 0.0), acquire=True)
    assert err_off[0] > 0.5


def _track_bumped(scene, health_on: bool, config: TrackerConfig | None = None,
                  duration_s: float = 2.0, bump_s: float = 1.0):
    """duration_s of frame sets; from bump_s camera cam0 is turned 0.5 deg about its optical
    axis (its blobs move 0-9 px, the centre's the least, so some stay inside the tracking gates)
    while the tracker keeps the calibration. Returns (time reported, 3-D RMS error of all
    markers over the last 0.5 s [mm])."""
    rig, layout, _ = scene
    moved = bumped_rig(rig, {"cam0": (np.array([0.0, 0.0, 1.0]), 0.5)})
    tracker = Tracker(rig, layout, config)
    health = CameraHealth(rig)
    rng = np.random.default_rng(4)
    reported, errors = None, []
    for k in range(int(duration_s * RATE_HZ)):
        t = k / RATE_HZ
        X = positions(layout, k)
        res = tracker.process(detections(moved if t >= bump_s else rig, X, rng), t)
        if health_on:
            for event in health.update(res):
                tracker.exclude_cameras(tracker.excluded | {event.camera})
                reported = event.time_s
        if t >= duration_s - 0.5:
            errors.append(np.linalg.norm(res.points_world_mm - X, axis=1))
    return reported, float(np.sqrt(np.mean(np.square(errors))))


@pytest.mark.slow
def test_a_bumped_camera_is_found_within_a_second_and_its_sightings_dropped(scene):
    """cam0 turned 0.5 deg about its optical axis at 1 s: the health monitor reports it within
    1 s (measured 0.1 s, 7 frame sets) and with its sightings dropped the markers are within
    0.03 mm RMS of the truth over the last 0.5 s (measured 0.021 mm, the 4-camera noise).
    Without the monitor the view-consistency test alone drops the bumped views (measured
    0.021 mm); with both off (consistency_px 0) the bumped views that stay inside the gates
    (below the 1.4 px view rejection) bias the markers to 0.16 mm RMS."""
    reported, rms_on = _track_bumped(scene, health_on=True)
    assert reported is not None and 1.0 <= reported <= 2.0
    assert rms_on < 0.03
    _, rms_consistency = _track_bumped(scene, health_on=False)
    assert rms_consistency < 0.03
    _, rms_off = _track_bumped(scene, health_on=False, config=TrackerConfig(consistency_px=0))
    assert rms_off > 0.1


def test_a_bumped_camera_is_reported_within_a_quarter_second(scene):
    """The fast form of the test above: cam0 turned 0.5 deg at 0.2 s of a 0.8 s run. The health
    monitor reports it within 0.25 s (measured 0.1 s, as in the 2 s run) and, with its sightings
    dropped, the markers over the last 0.5 s are within 0.03 mm RMS of the truth. A monitor
    that never reports, or reports the unmoved rig, fails here."""
    reported, rms_on = _track_bumped(scene, health_on=True, duration_s=0.8, bump_s=0.2)
    assert reported is not None and 0.2 <= reported <= 0.45
    assert rms_on < 0.03


@pytest.mark.medium
def test_camera_health_stays_quiet_on_a_calibrated_rig_with_ghosts_and_a_dark_camera(scene):
    """A calibrated rig, 5 ghosts per camera beside the markers (6-40 px), camera 3 dark for
    half the time: no camera is reported (the running residuals stay below 0.1 px, measured
    0.02 px), and the dark camera has no residual rather than a large one."""
    rig, layout, _ = scene
    tracker, health = Tracker(rig, layout), CameraHealth(rig)
    rng = np.random.default_rng(5)
    for k in range(90):
        X = positions(layout, k)
        uv = rig.project(X)
        ghosts = {c: uv[c, rng.choice(len(X), 5)] + rng.uniform(6, 40, (5, 2))
                  * rng.choice([-1, 1], (5, 2)) for c in range(len(rig))}
        dets = detections(rig, X, rng, extra=ghosts)
        if k % 2:
            dets[3] = Detections.empty(rig[3].name)
        res = tracker.process(dets, k / RATE_HZ)
        assert not health.update(res)
        if k % 2:
            r = set_residuals_px(rig, res.points_world_mm[res.measured], res.detections, 50.0, 4)
            assert np.isnan(r[3])
    assert max(health.running_residual_px(n) for n in rig.names) < 0.1
