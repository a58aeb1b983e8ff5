"""The compiled full search of object frames (irtrack.detect.tiles.tile_search) against its numpy
twin, object_frame.detect_object_frame: the same blobs, centroids, flags and the careful
path for merged and large blobs."""

import numpy as np
import pytest

from irtrack.detect.levels import DetectorConfig, estimate_levels
from irtrack.detect.object_frame import detect_object_frame, object_frame_levels
from irtrack.detect.tiles.tile_search import search_object_frames
from irtrack.detect.tiles.tile_set import tile_set
from irtrack.records.detections import FLAG_MERGED
from irtrack.records.errors import FrameError
from irtrack.records.frames import object_frame_from_image

from .._blobs import render


def _same(got, want, tol_px=1e-9):
    assert len(got) == len(want)
    np.testing.assert_allclose(got.uv_px, want.uv_px, rtol=0, atol=tol_px)
    np.testing.assert_array_equal(got.flags, want.flags)
    np.testing.assert_array_equal(got.area_px, want.area_px)
    np.testing.assert_allclose(got.peak, want.peak, rtol=1e-12)
    np.testing.assert_allclose(got.roundness, want.roundness, rtol=0, atol=1e-9)


@pytest.mark.parametrize("guard", [False, True])
def test_rendered_frames_give_the_numpy_search(guard):
    """5 cameras x 2 frame sets of the moving wing (with and without the guard ring): the
    same blobs in the same order, centroids <= 1e-9 px apart (measured 2.3e-13 px: the sums
    of the blob models in another order), flags and areas equal, roundness <= 1e-9."""
    from synthetic_data import wing
    from synthetic_data.renderer import Renderer
    from synthetic_data.sensor_model import SensorModel
    from synthetic_data.smartx_rig import default_rig

    rig = default_rig()
    layout = wing.default_layout()
    renderer = Renderer(rig, SensorModel(object_guard_ring=guard), seed=3)
    motion = wing.WingMotion(0.5, 0.7, 1.0, 11.0)
    n = 0
    for f in (0, 7):
        pose = motion.pose_at(f / 250.0)
        z = 4.0 * np.sin(6.0 * f / 250.0 + np.arange(12))
        frames, _ = renderer.render_object(f, wing.marker_positions_world(layout, z, pose),
                                           wing.led_normals_world(layout, pose))
        levels = [object_frame_levels(fr) for fr in frames]
        got = search_object_frames(tile_set(frames), range(len(frames)), levels)
        for c, fr in enumerate(frames):
            _same(got[c], detect_object_frame(fr, None, levels[c]))
            n += len(got[c])
    assert n >= 260


def test_merged_large_hot_and_edge_blobs():
    """A hand-made 96 x 96 frame: two LEDs 2.5 px apart (split, FLAG_MERGED), a large blob
    (sigma 3.2 px: its first moment), hot pixels (no 2 x 2 block: nothing), blobs on the
    border (FLAG_EDGE; the one cut at u = 1.2 px is elongated and split too, as
    detect_object_frame splits it) and isolated ones: equal to detect_object_frame, and
    only the cameras asked are searched."""
    rng = np.random.default_rng(5)
    uv = np.array([[20.0, 20.3], [22.5, 20.3], [60.2, 30.7], [1.2, 70.4], [50.3, 94.6],
                   [75.1, 75.8], [40.4, 60.2]])
    sigma = np.array([1.4, 1.4, 3.2, 1.5, 1.5, 1.3, 1.6])
    img = render((96, 96), uv, sigma, np.full(len(uv), 150.0), rng, hot=6)
    lv = estimate_levels(img)
    frame = object_frame_from_image("c", img, lv.threshold_dn, 8, 8.0)
    other = object_frame_from_image("d", np.full((96, 96), 8, np.uint8), lv.threshold_dn, 8, 8.0)
    got = search_object_frames(tile_set([other, frame]), [1], [lv, lv])
    assert list(got) == [1]
    want = detect_object_frame(frame, None, lv)
    _same(got[1], want)
    pair = np.linalg.norm(got[1].uv_px - [21.25, 20.3], axis=1) < 2.0
    assert pair.sum() == 2 and np.all(got[1].flags[pair] & FLAG_MERGED)
    assert len(got[1]) >= 7


def test_input_checks():
    img = np.full((32, 32), 8, np.uint8)
    img[10:14, 10:14] = 200
    frame = object_frame_from_image("c", img, 50, 8, 8.0)
    lv = estimate_levels(img)
    with pytest.raises(FrameError, match="not a multiple of"):
        search_object_frames(tile_set([frame]), [0], [lv], DetectorConfig(cluster_cell_px=3))
    low = lv.__class__(lv.background_dn, lv.noise_dn, 5.0, lv.saturation_dn)
    with pytest.raises(FrameError, match="above the threshold"):
        search_object_frames(tile_set([frame]), [0], [low])
