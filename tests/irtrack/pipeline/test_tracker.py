"""The Tracker end to end on projected truth + seeded centroid noise (no images):
a morphing, pitching, heaving wing over 5 (and 4) cameras, ghosts, occlusions."""

import numpy as np
import pytest

from irtrack.pipeline.tracker import Tracker, TrackerConfig
from irtrack.records.detections import Detections
from irtrack.records.errors import FrameError, SceneError
from irtrack.records.marker_flags import MARKER_FEW_VIEWS, MARKER_LOST, MARKER_PREDICTED
from irtrack.records.markers import MarkerLayout
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import WingMotion, default_layout, marker_positions_world

FPS = 250.0


def truth(layout, f):
    t = f / FPS
    z = 5.0 * np.sin(2 * np.pi * 3.0 * t + np.arange(12))
    pose = WingMotion(pitch_amplitude_deg=0.5, heave_amplitude_mm=1.0).pose_at(t)
    return t, z, pose, marker_positions_world(layout, z, pose)


def frame_set(rig, X, rng, noise_px=0.03, ghosts=0, hide=None, cameras=None):
    """Shuffled noisy Detections per camera; `hide` = {camera index: marker indices}."""
    px = rig.project(X) + rng.normal(0, noise_px, (len(rig), len(X), 2))
    out = {}
    for k, cam in enumerate(rig):
        keep = np.ones(len(X), bool)
        if hide and k in hide:
            keep[hide[k]] = False
        p = px[k, keep]
        p = np.concatenate([p, rng.uniform(50, 2000, (ghosts, 2))])
        p = p[rng.permutation(len(p))]
        one = np.ones(len(p))
        out[cam.name] = Detections(cam.name, p, one, one, one, np.zeros(len(p), np.uint8))
    return out


def run(rig, layout, n_frames, rng, config=None, **kw):
    tracker = Tracker(rig, layout, config)
    res, tru = [], []
    for f in range(n_frames):
        t, z, pose, X = truth(layout, f)
        hide = kw.get("hide_fn", lambda f: None)(f)
        res.append(tracker.process(frame_set(rig, X, rng, ghosts=kw.get("ghosts", 0),
                                             hide=hide), t))
        tru.append((z, pose, X))
    return res, tru


@pytest.fixture(scope="module")
def layout():
    return default_layout()


@pytest.mark.parametrize("n_cams", [5, 4])
@pytest.mark.medium
def test_tracks_morphing_wing(layout, n_cams):
    """250 frame sets, 0.03 px noise, 3 ghost blobs per camera and frame. Measured
    (5 cameras): 3-D RMS 0.030 mm, z RMS 0.030 mm, Euler RMS 0.006 deg; 100 %
    labeled, 1 acquisition. A broken stage (wrong labels, bridged instead of measured,
    F_B from a wrong fit) fails by orders of magnitude."""
    rig = default_rig(n_cams)
    res, tru = run(rig, layout, 250, np.random.default_rng(n_cams), ghosts=3)
    X = np.array([t[2] for t in tru])
    P = np.array([r.points_world_mm for r in res])
    err = np.linalg.norm(P - X, axis=2)
    assert np.isfinite(err).all()  # every marker labeled in every frame set
    assert err.max() < 0.3  # never the wrong marker (neighbours are >= 125 mm apart)
    assert np.sqrt(np.mean(err**2)) < 0.045
    z_err = np.array([r.z_mm for r in res]) - np.array([t[0] for t in tru])
    assert np.sqrt(np.mean(z_err**2)) < 0.045
    e_err = np.rad2deg(np.array([r.body_frame.euler_rad for r in res])
                       - np.array([t[1].euler_rad for t in tru]))
    assert np.sqrt(np.mean(e_err**2)) < 0.01
    assert [r.mode for r in res].count("acquire") == 1
    assert not any((r.flags & (MARKER_PREDICTED | MARKER_LOST)).any() for r in res)
    assert res[-1].timing_s["total"] > 0 and set(res[-1].timing_s) >= {"match", "triangulate"}


def test_gap_bridged_then_lost_then_picked_up(layout):
    """te05 hidden in all cameras for frames 20-24 (bridged by the prediction,
    flagged, within 1 mm) and marker fx08 for 40-79 (lost after max_gap_frames = 10, NaN, then
    picked up again from its F_B position when it reappears)."""
    te = layout.index("te05")
    fx = layout.index("fx08")

    def hide(f):
        h = []
        if 20 <= f < 25:
            h.append(te)
        if 40 <= f < 80:
            h.append(fx)
        return dict.fromkeys(range(5), h) if h else None

    res, tru = run(default_rig(), layout, 100, np.random.default_rng(1), hide_fn=hide)
    for f in range(20, 25):
        assert res[f].flags[te] & MARKER_PREDICTED
        # constant-velocity prediction of a 5 mm, 3 Hz morph over <= 20 ms: measured 0.62 mm
        assert np.linalg.norm(res[f].points_world_mm[te] - tru[f][2][te]) < 1.0
    assert not res[25].flags[te] & MARKER_PREDICTED
    for f in range(40, 50):
        assert res[f].flags[fx] & MARKER_PREDICTED
    for f in range(50, 80):
        assert res[f].flags[fx] & MARKER_LOST and np.isnan(res[f].points_world_mm[fx]).all()
    for f in range(80, 100):
        assert res[f].flags[fx] == 0
        assert np.linalg.norm(res[f].points_world_mm[fx] - tru[f][2][fx]) < 0.3
    assert all(r.mode == "track" for r in res[1:])


def test_marker_seen_by_one_camera_is_nan_and_flagged(layout):
    """te07 visible in camera 0 only from the start: NaN with MARKER_FEW_VIEWS, the
    rest of the wing unaffected."""
    te = layout.index("te07")
    hide = {k: [te] for k in range(1, 5)}
    res, tru = run(default_rig(), layout, 5, np.random.default_rng(2),
                   hide_fn=lambda f: hide)
    for r in res:
        assert np.isnan(r.points_world_mm[te]).all()
        assert r.flags[te] & MARKER_FEW_VIEWS or r.flags[te] & MARKER_LOST
        assert np.isnan(r.z_mm[6]) and np.isfinite(np.delete(r.z_mm, 6)).all()
    assert res[-1].flags[te] & MARKER_FEW_VIEWS


def test_3d_ghost_never_labeled(layout):
    """A reflection-like ghost: a consistent 3-D point seen by every camera, 60 mm
    from te03, is triangulated but never labeled."""
    rig = default_rig()
    rng = np.random.default_rng(3)
    tracker = Tracker(rig, layout)
    te3 = layout.index("te03")
    for f in range(30):
        t, z, pose, X = truth(layout, f)
        ghost = X[te3] + np.array([0.0, 0.0, -60.0])
        r = tracker.process(frame_set(rig, np.vstack([X, ghost]), rng), t)
        assert np.linalg.norm(r.points_world_mm - X, axis=1).max() < 0.3
        assert np.linalg.norm(r.points_world_mm - ghost, axis=1).min() > 50


def test_camera_names_checked(layout):
    tracker = Tracker(default_rig(), layout)
    with pytest.raises(FrameError, match=r"camera\(s\) \['camX'\].*not in the calibration"):
        tracker.process({"camX": Detections.empty("camX")})
    with pytest.raises(FrameError, match="5 cameras"):
        tracker.process([Detections.empty("cam0")])


def test_scene_without_body_frame_markers(layout):
    bad = MarkerLayout(layout.names, layout.body_mm, layout.roles, layout.stations,
                       layout.modules, layout.body_frame_markers)
    object.__setattr__(bad, "body_frame_markers", ("box_root", "box_tip"))
    with pytest.raises(SceneError, match="three wing-box markers"):
        Tracker(default_rig(), bad)


def test_config_validated():
    with pytest.raises(ValueError, match="gate_px"):
        TrackerConfig(gate_px=0.0)


def test_ghost_next_to_a_hidden_marker_is_not_labeled(layout):
    """te03 hidden in every camera for frames 10-15 while a 3-D-consistent ghost sits
    12 mm from it: te03 is bridged (flagged), the ghost stays unlabeled; the same ghost
    40 mm away while te03 is lost (frames 10-39) is not picked up either."""
    rig = default_rig()
    rng = np.random.default_rng(4)
    te3 = layout.index("te03")
    for offset_mm, hidden in ((12.0, range(10, 16)), (40.0, range(10, 40))):
        tracker = Tracker(rig, layout)
        for f in range(max(hidden) + 5):
            t, z, pose, X = truth(layout, f)
            ghost = X[te3] + np.array([0.0, offset_mm, 0.0])
            shown = np.vstack([np.delete(X, te3, axis=0), ghost]) if f in hidden else X
            r = tracker.process(frame_set(rig, shown, rng), t)
            got = r.points_world_mm[te3]
            if f in hidden:
                assert r.flags[te3] & (MARKER_PREDICTED | MARKER_LOST)
                assert np.isnan(got).all() or np.linalg.norm(got - ghost) > offset_mm / 2
            else:
                assert np.linalg.norm(got - X[te3]) < 0.3


@pytest.mark.parametrize("mode", ["grayscale", "object"])
def test_rendered_images_and_object_frames(layout, mode):
    """Whole frames (through the tracking windows) and object-mode tiles (1024 x 1024
    rendered, 6 frame sets): every marker labeled within 0.15 mm of the truth
    (measured max 0.068 mm whole frames, 0.071 mm object mode)."""
    from synthetic_data.renderer import Renderer
    from synthetic_data.wing import led_normals_world

    rig = default_rig(5, (1024, 1024))
    renderer = Renderer(rig, seed=2)
    tracker = Tracker(rig, layout)
    for f in range(6):
        t, z, pose, X = truth(layout, f)
        render = renderer.render_grayscale if mode == "grayscale" else renderer.render_object
        frames, _ = render(f, X, led_normals_world(layout, pose))
        r = tracker.process(frames, t)
        assert np.linalg.norm(r.points_world_mm - X, axis=1).max() < 0.15
        assert r.mode == ("acquire" if f == 0 else "track")
        assert len(r.detections) == 5 and r.timing_s["detect"] > 0


def test_object_frames_through_windows_canvas(layout):
    """object_frames="windows": tiles pasted into a reused canvas equal
    ObjectFrame.to_image() in every frame set, and the wing is tracked within 0.15 mm
    (measured max 0.08 mm on 2048 x 2048; the tiles path 0.04 mm)."""
    from synthetic_data.renderer import Renderer
    from synthetic_data.wing import led_normals_world

    rig = default_rig(5, (1024, 1024))
    renderer = Renderer(rig, seed=3)
    tracker = Tracker(rig, layout, TrackerConfig(object_frames="windows"))
    for f in range(5):
        t, z, pose, X = truth(layout, f)
        frames, _ = renderer.render_object(f, X, led_normals_world(layout, pose))
        r = tracker.process(frames, t)
        assert np.linalg.norm(r.points_world_mm - X, axis=1).max() < 0.15
        canvases = [tracker.inputs._canvases[k][0] for k in range(5)]
        assert all(np.array_equal(c, fr.to_image()) for c, fr in zip(canvases, frames,
                                                                          strict=True))
    with pytest.raises(ValueError, match="object_frames"):
        TrackerConfig(object_frames="mosaic")
