"""Full-frame detection (irtrack.detect.full_frame): flags, uint16 frames, input errors,
and the renderer's own frames end to end."""

import math

import numpy as np
import pytest

from irtrack.detect.full_frame import detect_image
from irtrack.detect.levels import DetectorConfig
from irtrack.records.detections import FLAG_EDGE, FLAG_SATURATED
from irtrack.records.errors import FrameError

from ._blobs import grid_blobs, nearest, render


def test_saturated_and_edge_flags():
    """A blob clipped at 255 is flagged saturated and still centred within 0.05 px; a
    blob 1 px from the border is flagged edge."""
    rng = np.random.default_rng(7)
    uv = np.array([[50.4, 50.7], [1.3, 80.2]])
    img = render((120, 120), uv, 1.6, np.array([900.0, 150.0]), rng)
    det = detect_image(img, "cam0")
    d, j = nearest(uv, det.uv_px)
    assert det.flags[j[0]] & FLAG_SATURATED and not det.flags[j[0]] & FLAG_EDGE
    assert d[0] < 0.05
    assert det.flags[j[1]] & FLAG_EDGE


def test_uint16_frames():
    """12-bit frames in uint16 give the same blobs (within 0.03 px of the truth)."""
    rng = np.random.default_rng(9)
    uv = grid_blobs(rng, 4, 30)
    img = render((150, 150), uv, 1.4, 2000.0, rng, max_dn=4095)
    det = detect_image(img, "cam0", DetectorConfig(saturation_dn=4095))
    d, _ = nearest(uv, det.uv_px)
    assert len(det) == len(uv) and d.max() < 0.03 and not np.any(det.flags & FLAG_SATURATED)


def test_bad_input_raises_clear_errors():
    rng = np.random.default_rng(11)
    good = render((64, 64), np.array([[30.0, 30.0]]), 1.5, 150.0, rng)
    with pytest.raises(FrameError, match="uint8 or uint16.*float64"):
        detect_image(good.astype(np.float64), "cam0")
    with pytest.raises(FrameError, match="2-D.*\\(64, 64, 3\\)"):
        detect_image(np.dstack([good] * 3), "cam0")
    with pytest.raises(FrameError, match="smaller than 8 x 8"):
        detect_image(good[:4, :4], "cam0")
    with pytest.raises(FrameError, match="numpy array"):
        detect_image([[1, 2], [3, 4]], "cam0")
    with pytest.raises(FrameError, match="cam3.*over-exposed"):
        detect_image(np.full((2048, 2048), 255, np.uint8), "cam3")
    half = np.full((512, 512), 8, np.uint8)
    half[:200] = 255  # 39 % bright: refused, never a million blobs
    with pytest.raises(FrameError, match="39.1 % of pixels.*over-exposed"):
        detect_image(half, "cam0")
    noisy = rng.integers(0, 256, (512, 512)).astype(np.uint8)
    with pytest.raises(FrameError, match="over-exposed|blobs"):
        detect_image(noisy, "cam0", DetectorConfig(threshold_dn=100))
    assert len(detect_image(np.zeros((512, 512), np.uint8), "cam0")) == 0


def test_renderer_frames_end_to_end():
    """The renderer's default rig (5 x 2048^2) and wing, 2 frames: every visible LED
    found, 2-D RMS <= 0.04 px (measured 0.019 px), no false detection."""
    from synthetic_data import wing
    from synthetic_data.renderer import Renderer
    from synthetic_data.smartx_rig import default_rig

    rig = default_rig()
    renderer = Renderer(rig, seed=5)
    layout = wing.default_layout()
    points = wing.marker_positions_world(layout, np.zeros(12), wing.BASELINE_POSE)
    errs, n_fp = [], 0
    for frame in range(2):
        images, truth = renderer.render_grayscale(frame, points,
                                                  wing.led_normals_world(layout))
        for c, img in enumerate(images):
            det = detect_image(img, rig.names[c])
            t = truth.uv_px[c][truth.visible[c]]
            d, _ = nearest(t, det.uv_px)
            assert d.max() < 0.2
            errs.append(d)
            n_fp += int((nearest(det.uv_px, truth.uv_px[c])[0] > 3).sum())
    rms = math.sqrt(np.mean(np.concatenate(errs) ** 2))
    assert rms <= 0.04 and n_fp == 0
