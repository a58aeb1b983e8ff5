"""Full-frame detection (irtrack.segment) and brightness advice, against known blobs.

Blobs are rendered here as pixel-integrated Gaussians (as synthetic_data.renderer
does) with the renderer's default sensor: background 8 DN, read noise 2 DN, shot
noise 0.05 DN/e-, 8 bit; plus end-to-end checks on the renderer's own frames.
"""

import math

import numpy as np
import pytest
from scipy.special import erf

from irtrack.brightness import brightness_report, format_report
from irtrack.detections import FLAG_EDGE, FLAG_MERGED, FLAG_SATURATED, FLAG_SPLIT, Detections
from irtrack.errors import ConfigError, FrameError
from irtrack.segment import (
    DetectorConfig,
    centroid_crb_px,
    detect_image,
    detect_object_frame,
    estimate_levels,
)

BG, READ, GAIN = 8.0, 2.0, 0.05


def render(shape, uv, sigma, peak, rng, hot=0, max_dn=255, noise=True):
    """(h, w) frame of pixel-integrated Gaussian blobs, peak [DN above BG] of a centred
    blob's continuous profile, shot + read noise, `hot` hot pixels of 20-120 DN."""
    h, w = shape
    signal = np.zeros(shape)
    for (u, v), s, a in zip(np.atleast_2d(uv), np.broadcast_to(sigma, len(np.atleast_2d(uv))),
                            np.broadcast_to(peak, len(np.atleast_2d(uv))), strict=True):
        r = int(5 * s) + 2
        iu, iv = int(round(u)), int(round(v))
        cols = np.arange(max(iu - r, 0), min(iu + r + 1, w))
        rows = np.arange(max(iv - r, 0), min(iv + r + 1, h))
        k = 1.0 / (math.sqrt(2.0) * s)
        gx = 0.5 * (erf((cols + 0.5 - u) * k) - erf((cols - 0.5 - u) * k))
        gy = 0.5 * (erf((rows + 0.5 - v) * k) - erf((rows - 0.5 - v) * k))
        flux = a * 2.0 * math.pi * s * s
        signal[np.ix_(rows, cols)] += flux * np.outer(gy, gx)
    if hot:
        hp = rng.integers(0, min(shape), (hot, 2))
        signal[hp[:, 0], hp[:, 1]] += rng.uniform(20, 120, hot)
    value = BG + signal
    if noise:
        value = value + np.sqrt(READ**2 + GAIN * signal) * rng.standard_normal(shape)
    return np.clip(np.rint(value), 0, max_dn).astype(np.uint8 if max_dn == 255 else np.uint16)


def crb_px(sigma, peak):
    """Cramer-Rao bound of one centroid coordinate [px] for this noise model."""
    return float(centroid_crb_px(sigma, peak, READ, GAIN))


def test_cramer_rao_bound_closed_form():
    """Constant noise, wide blob: the bound tends to sqrt(2 noise^2 / (pi peak^2))."""
    got = centroid_crb_px(3.0, 100.0, 2.0, 0.0, quantisation=False)
    assert got == pytest.approx(math.sqrt(2 * 4.0 / (math.pi * 100.0**2)), rel=0.03)
    assert centroid_crb_px(1.5, 150.0, 2.0, 0.05) > centroid_crb_px(1.5, 150.0, 2.0, 0.0)


def nearest(truth, found):
    d = np.linalg.norm(truth[:, None, :] - found[None, :, :], axis=2)
    return d.min(axis=1), d.argmin(axis=1)


def grid_blobs(rng, n_side, spacing, jitter=True):
    g = (np.arange(n_side) + 1.0) * spacing
    uv = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    return uv + (rng.uniform(0, 1, uv.shape) if jitter else 0)


def test_isolated_centroids_near_cramer_rao_bound():
    """432 isolated blobs, sigma 1.2-1.7 px, peaks 90-220 DN: 2-D RMS error within 1.3x
    the Cramer-Rao bound. Measured 0.0220 px RMS (2-D) vs bound 0.0216 px; bias
    < 0.0015 px per axis. A fixed-weight window centroid gave up to 2.2x the bound."""
    rng = np.random.default_rng(1)
    errs, bounds = [], []
    for _ in range(3):
        uv = grid_blobs(rng, 12, 40)
        sigma = rng.uniform(1.2, 1.7, len(uv))
        peak = rng.uniform(90, 220, len(uv))
        img = render((520, 520), uv, sigma, peak, rng)
        det = detect_image(img, "cam0")
        assert len(det) == len(uv)
        d, j = nearest(uv, det.uv_px)
        assert d.max() < 0.2
        errs.append(det.uv_px[j] - uv)
        bounds += [crb_px(s, a) for s, a in zip(sigma, peak, strict=True)]
    e = np.concatenate(errs)
    rms = math.sqrt(np.mean(np.sum(e**2, axis=1)))
    bound = math.sqrt(2 * np.mean(np.square(bounds)))
    assert rms <= 1.3 * bound, (rms, bound)
    assert rms <= 0.04
    assert np.all(np.abs(e.mean(axis=0)) < 0.005)


def test_noise_free_centroid_is_unbiased():
    """Noise-free (8-bit rounded) pixel-integrated blobs at random subpixel phases,
    sigma 1.0-2.0 px: error < 0.005 px (measured max 0.0035 px, from the rounding)."""
    rng = np.random.default_rng(2)
    uv = grid_blobs(rng, 8, 30)
    sigma = np.linspace(1.0, 2.0, len(uv))
    img = render((270, 270), uv, sigma, 180.0, rng, noise=False)
    det = detect_image(img, "cam0", DetectorConfig(threshold_dn=20))
    d, _ = nearest(uv, det.uv_px)
    assert len(det) == len(uv) and d.max() < 0.005


def test_recall_and_no_false_detections_with_hot_pixels():
    """A 2048 x 2048 frame, 27 LEDs of peak 45-230 DN and 40 hot pixels (20-120 DN):
    every LED found within 0.15 px, no false detection (hot pixels fail the opening)."""
    rng = np.random.default_rng(3)
    n_fp = 0
    for _ in range(2):
        uv = rng.uniform(30, 2018, (27, 2))
        img = render((2048, 2048), uv, rng.uniform(1.2, 1.6, 27), rng.uniform(45, 230, 27),
                     rng, hot=40)
        det = detect_image(img, "cam0")
        d, _ = nearest(uv, det.uv_px)
        assert d.max() < 0.15
        n_fp += int((nearest(det.uv_px, uv)[0] > 3).sum())
    assert n_fp == 0


@pytest.mark.parametrize("separation_sigma", [2.0, 2.5, 3.0, 4.0])
def test_merged_pairs_are_split(separation_sigma):
    """Touching pairs >= 2 sigma apart (sigma 1.5 px, equal and 2:1 peaks): split into
    two observations flagged merged|split, both within 0.2 px. Measured worst 0.072 px
    over all separations, ratios and angles."""
    rng = np.random.default_rng(4)
    sigma = 1.5
    for ratio in (1.0, 0.5):
        for angle in (0.0, 0.7, 1.9):
            c = np.array([60.3, 58.7])
            e = np.array([math.cos(angle), math.sin(angle)]) * separation_sigma * sigma / 2
            uv = np.stack([c + e, c - e])
            img = render((120, 120), uv, sigma, np.array([200.0, 200.0 * ratio]), rng)
            det = detect_image(img, "cam0")
            assert len(det) == 2, (separation_sigma, ratio, angle, det.uv_px)
            assert np.all(det.flags & FLAG_MERGED) and np.all(det.flags & FLAG_SPLIT)
            d, j = nearest(uv, det.uv_px)
            assert d.max() <= 0.2 and len(set(j)) == 2


def test_pair_too_close_to_split_is_flagged_never_silent():
    """Pairs 1.5 sigma apart are never reported as one unflagged blob."""
    rng = np.random.default_rng(5)
    for angle in (0.0, 1.0, 2.0):
        c = np.array([40.0, 40.0])
        e = np.array([math.cos(angle), math.sin(angle)]) * 1.5 * 1.5 / 2
        img = render((80, 80), np.stack([c + e, c - e]), 1.5, 200.0, rng)
        det = detect_image(img, "cam0")
        assert len(det) >= 1 and np.all(det.flags & FLAG_MERGED)


def test_single_blobs_are_not_split():
    """200 noisy single blobs of sigma 1.0-1.8 px: none flagged merged."""
    rng = np.random.default_rng(6)
    uv = grid_blobs(rng, 14, 30)
    img = render((450, 450), uv, rng.uniform(1.0, 1.8, len(uv)), rng.uniform(60, 230, len(uv)),
                 rng)
    det = detect_image(img, "cam0")
    assert len(det) == len(uv)
    assert not np.any(det.flags & FLAG_MERGED)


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


def test_large_saturated_blob_is_one_observation():
    """A very bright blob (sigma 3 px, wider than the centroid window) gives one
    observation, saturated, within 0.1 px, not a merged pair."""
    rng = np.random.default_rng(8)
    uv = np.array([[60.2, 61.6]])
    det = detect_image(render((120, 120), uv, 3.0, 2000.0, rng), "cam0")
    assert len(det) == 1 and det.flags[0] & FLAG_SATURATED and not det.flags[0] & FLAG_MERGED
    assert np.linalg.norm(det.uv_px[0] - uv[0]) < 0.1


def test_uint16_frames():
    """12-bit frames in uint16 give the same blobs (within 0.03 px of the truth)."""
    rng = np.random.default_rng(9)
    uv = grid_blobs(rng, 4, 30)
    img = render((150, 150), uv, 1.4, 2000.0, rng, max_dn=4095)
    det = detect_image(img, "cam0", DetectorConfig(saturation_dn=4095))
    d, _ = nearest(uv, det.uv_px)
    assert len(det) == len(uv) and d.max() < 0.03 and not np.any(det.flags & FLAG_SATURATED)


def test_levels_from_background_statistics():
    """Background 8 DN and noise ~2 DN are recovered from a frame with blobs; the
    automatic threshold is background + max(6 sigma, 12 DN)."""
    rng = np.random.default_rng(10)
    img = render((512, 512), grid_blobs(rng, 5, 80), 1.5, 200.0, rng)
    lv = estimate_levels(img)
    assert abs(lv.background_dn - 8) <= 0.5 and 1.7 < lv.noise_dn < 2.4
    assert lv.threshold_dn == pytest.approx(lv.background_dn + max(6 * lv.noise_dn, 12.0))
    assert lv.saturation_dn == 255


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


def test_config_validation():
    with pytest.raises(ConfigError, match="window_radius_px"):
        DetectorConfig(window_radius_px=1)
    with pytest.raises(ConfigError, match="merge_roundness"):
        DetectorConfig(merge_roundness=1.5)
    with pytest.raises(ConfigError, match="unknown key.*'treshold_dn'"):
        DetectorConfig.from_dict({"treshold_dn": 30})
    assert DetectorConfig.from_dict({"threshold_dn": 30}).threshold_dn == 30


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


def test_object_mode_gives_the_full_frame_centroids():
    """Object-mode tiles of the renderer go through the same centroid code: the same
    LEDs, centroids within 0.04 px of the full frame's and RMS <= 0.03 px from the
    truth. Unsent tiles drop the faint rim of a blob; the imputation of those pixels
    from the blob model brings the worst difference from 0.100 to 0.022 px and the RMS
    from 0.030 to 0.018 px (full frame 0.018 px; 5 cameras, 3 frames)."""
    from synthetic_data import wing
    from synthetic_data.renderer import Renderer
    from synthetic_data.smartx_rig import default_rig

    rig = default_rig(n_cameras=3)
    renderer = Renderer(rig, seed=6)
    layout = wing.default_layout()
    points = wing.marker_positions_world(layout, np.zeros(12), wing.BASELINE_POSE)
    normals = wing.led_normals_world(layout)
    images, truth = renderer.render_grayscale(0, points, normals)
    objects, _ = renderer.render_object(0, points, normals)
    errs = []
    for c in range(3):
        full = detect_image(images[c], rig.names[c])
        obj = detect_object_frame(objects[c])
        assert obj.camera == rig.names[c] and len(obj) == len(full)
        d, _ = nearest(full.uv_px, obj.uv_px)
        assert d.max() < 0.04
        t = truth.uv_px[c][truth.visible[c]]
        errs.append(nearest(t, obj.uv_px)[0])
    assert math.sqrt(np.mean(np.concatenate(errs) ** 2)) <= 0.03


def test_brightness_report_counts_and_advice():
    """Saturated and merged counts per camera, and the direction of the advice."""
    rng = np.random.default_rng(12)
    bright = render((200, 200), np.array([[50.0, 50.0], [120.0, 60.0], [125.0, 62.5]]), 1.5,
                    900.0, rng)
    dim = render((200, 200), np.array([[50.0, 50.0]]), 1.5, 30.0, rng)
    ok = render((200, 200), np.array([[50.0, 50.0], [150.0, 150.0]]), 1.5, 150.0, rng)
    dets = [detect_image(bright, "camA"), detect_image(dim, "camB"), detect_image(ok, "camC"),
            detect_image(ok, "camC")]
    report = brightness_report(dets)
    a, b, c = report["camA"], report["camB"], report["camC"]
    assert a.n_saturated == a.n_blobs >= 2 and a.n_merged >= 1
    assert a.advice.startswith("lower")
    assert b.advice.startswith("raise") and b.n_blobs == 1
    assert c.n_frames == 2 and c.n_blobs == 4 and c.advice.startswith("ok")
    assert "camA" in format_report(report)
    empty = brightness_report([Detections.empty("camD")])["camD"]
    assert empty.n_blobs == 0 and "no blobs" in empty.advice


def test_sparse_opening_equals_the_dense_opening():
    """The even-row seeds + 5 x 3 neighbourhoods give exactly the pixels of a dense
    2 x 2 opening, each once, on 200 random masks (borders included)."""
    from irtrack.segment import Levels, _bright_points, opened_mask

    rng = np.random.default_rng(13)
    levels = Levels(0.0, 1.0, 50.0, 255.0)
    cfg = DetectorConfig(max_bright_fraction=1.0)
    for _ in range(200):
        h, w = rng.integers(8, 40, 2)
        img = ((rng.random((h, w)) < rng.uniform(0.1, 0.7)) * 100).astype(np.uint8)
        got = _bright_points(img, levels, cfg, "cam0")
        assert len(np.unique(got)) == len(got)
        np.testing.assert_array_equal(np.sort(got), np.flatnonzero(opened_mask(img > 50)))
