"""Each compiled kernel of the tile windows against its numpy twin.

The kernels (irtrack.detect.tiles.tile_pixels, tile_centroid) follow numpy functions of
irtrack.detect.seeds / centroid / object_frame step for step, with the same formulas;
loops sum in another order than numpy's matrix products, so the floating-point pairs
agree to rounding, the integer and boolean ones exactly. Inputs are seeded noisy
Gaussian blobs (tests/irtrack/detect/_blobs.py). The whole kernel is compared with
windows.detect_windows and object_frame.detect_object_frame in test_tile_windows.py.
"""

import numpy as np
import pytest

from irtrack.detect import centroid as np_centroid
from irtrack.detect.centroid import centroid_windows, gather_windows, window_moments
from irtrack.detect.levels import DetectorConfig, estimate_levels
from irtrack.detect.object_frame import IMPUTE_EXTRA_PX, impute
from irtrack.detect.tiles.tile_centroid import (
    COL_AMPLITUDE,
    COL_AREA,
    COL_OK,
    COL_PEAK,
    COL_ROUNDNESS,
    COL_SATURATED,
    COL_SIGMA,
    COL_U,
    COL_V,
    N_COLUMNS,
    blob_centroid,
    blob_sigma,
    bright_moments,
    newton_centroid,
)
from irtrack.detect.tiles.tile_pixels import (
    MODEL_AMPLITUDE,
    MODEL_SIGMA,
    MODEL_U,
    MODEL_V,
    BlobModels,
    CameraPass,
    TileImages,
    camera_pixels,
    fill_window,
    model_profiles,
    model_tables,
    opened,
    opened_rows,
    patch_pass,
    read_known,
)
from irtrack.records.detections import FLAG_SATURATED
from irtrack.records.frames import object_frame_from_image

from .._blobs import grid_blobs, render
from .._opening import opened_mask


def tile_images(frames) -> TileImages:
    """TileImages of ObjectFrames with its lut filled (tile_windows_kernel does it)."""
    t = frames[0].tile_px
    sizes = np.array([fr.size_px for fr in frames], dtype=np.int64)
    tiles = np.concatenate([fr.tiles for fr in frames])
    origins = np.concatenate([fr.origins_px for fr in frames]).astype(np.int64)
    cams = np.repeat(np.arange(len(frames)), [len(fr.tiles) for fr in frames])
    lut = np.full((len(frames), -(-sizes[:, 1].max() // t), -(-sizes[:, 0].max() // t)), -1,
                  np.int32)
    lut[cams, origins[:, 1] // t, origins[:, 0] // t] = np.arange(len(tiles))
    return TileImages(tiles, lut, t, sizes)


@pytest.fixture(scope="module")
def scene():
    """A 200 x 200 frame of 16 noisy blobs (sigma 1.1-1.8 px, peaks 40-230 DN, two of
    them saturated), its levels, and its object frame (lit tiles only)."""
    rng = np.random.default_rng(31)
    uv = grid_blobs(rng, 4, 44)
    sigma = rng.uniform(1.1, 1.8, len(uv))
    peak = rng.uniform(40, 230, len(uv))
    peak[[3, 9]] = 600.0
    img = render((200, 200), uv, sigma, peak, rng)
    lv = estimate_levels(img)
    frame = object_frame_from_image("c", img, lv.threshold_dn, 8, 8.0)
    return img, lv, frame, uv


def test_opened_equals_opened_mask():
    """1000 random masks of 2 x 2 to 16 x 16 px at fill fractions 0.1-0.9: the compiled
    2 x 2 opening equals the dense opened_mask pixel for pixel (booleans: exact)."""
    rng = np.random.default_rng(1)
    for _ in range(1000):
        k = int(rng.integers(2, 17))
        mask = rng.random((k, k)) < rng.uniform(0.1, 0.9)
        out = np.empty((k, k), bool)
        opened(mask, out)
        np.testing.assert_array_equal(out, opened_mask(mask))


def test_opened_rows_equal_opened_mask():
    """The same 1000 random masks as bit rows: the opening by bit operations equals
    the dense opened_mask pixel for pixel (exact)."""
    rng = np.random.default_rng(1)
    for _ in range(1000):
        k = int(rng.integers(2, 17))
        mask = rng.random((k, k)) < rng.uniform(0.1, 0.9)
        rows = np.zeros((2, k), np.int64)
        rows[0] = (mask * (1 << np.arange(k))).sum(axis=1)
        opened_rows(rows, k)
        got = (rows[1][:, None] >> np.arange(k)) & 1 == 1
        np.testing.assert_array_equal(got, opened_mask(mask))


def test_fill_window_reads_the_frame_gather_windows_reads(scene):
    """Windows of 11 x 11 px at 400 centres of a tiled frame (tiles of 8 px, only the lit
    ones sent; half the centres random, over the border too, half within 8 px of a
    blob): sent pixels equal centroid.gather_windows on the pasted frame
    (ObjectFrame.to_image) exactly, every unsent or off-sensor pixel reads fill_dn."""
    img, lv, frame, uv = scene
    images = tile_images([frame])
    pasted = frame.to_image()
    rng = np.random.default_rng(2)
    near = np.rint(uv).astype(int)[rng.integers(0, len(uv), 200)]
    centres = np.concatenate([rng.integers(-3, 203, (200, 2)),
                              near + rng.integers(-8, 9, (200, 2))])
    pixels = camera_pixels(images, 0)
    out = np.empty((11, 11))
    want, valid = gather_windows(pasted, centres, 5)
    n_sent = 0
    for (cu, cv), w, ok in zip(centres, want, valid, strict=True):
        fill_window(out, pixels, int(cu), int(cv), 8.0)
        u = cu - 5 + np.arange(11)
        v = cv - 5 + np.arange(11)
        sent = ok & (images.lut[0][np.clip(v, 0, 199) // 8][:, np.clip(u, 0, 199) // 8] >= 0)
        np.testing.assert_array_equal(out[sent], w[sent])
        assert np.all(out[~sent] == 8.0)
        n_sent += sent.sum()
    assert n_sent > 10000  # measured 14003 of the 48400 window pixels


def test_patch_pass_models_equal_impute(scene):
    """With use_model, the unsent pixels of a patch read background + the Gaussian models
    (their tables and profiles), as object_frame.impute fills a mosaic: 16 blob models,
    15 x 15 patches at every blob, agreement <= 1e-13 DN (measured 1.8e-15 DN: numpy's and
    libm's exp may differ in the last bit) and the sent pixels equal."""
    img, lv, frame, uv = scene
    images = tile_images([frame])
    known = np.zeros(img.shape, bool)
    for u0, v0 in frame.origins_px:
        known[v0:v0 + 8, u0:u0 + 8] = True
    blobs = centroid_windows([img], np.zeros(len(uv), int), np.rint(uv).astype(int),
                             [lv.background_dn], [lv.threshold_dn], [lv.saturation_dn])
    assert blobs.ok.all()
    radius = DetectorConfig().window_radius_px + IMPUTE_EXTRA_PX
    want = impute(img, known, blobs, lv.background_dn, radius)
    n = len(uv)
    params = np.empty((n, 4))
    params[:, MODEL_U], params[:, MODEL_V] = blobs.uv_px.T
    params[:, MODEL_SIGMA], params[:, MODEL_AMPLITUDE] = blobs.sigma_px, blobs.amplitude_dn
    models = BlobModels(params, radius, np.zeros((2, n, 2 * radius + 1)))
    model_tables(models, np.ones(n, bool))
    cam = CameraPass(0, 8.0, lv.background_dn, lv.threshold_dn, lv.saturation_dn, True, n)
    p = 15
    known_px, unsent = np.empty((p, p)), np.empty((p, p), bool)
    values, signal = np.empty((p, p)), np.empty((p, p))
    profiles = np.zeros((2, n, p))
    worst = 0.0
    for cu, cv in np.rint(uv).astype(int):
        read_known(known_px, unsent, camera_pixels(images, 0), int(cu), int(cv))
        model_profiles(profiles, models, np.arange(n), n, int(cu) - 7, int(cv) - 7, p)
        patch_pass(values, signal, known_px, unsent, cam, profiles)
        w = want[cv - 7:cv + 8, cu - 7:cu + 8]
        k = known[cv - 7:cv + 8, cu - 7:cu + 8]
        np.testing.assert_array_equal(~unsent, k)
        np.testing.assert_array_equal(values[k], w[k])
        np.testing.assert_array_equal(signal, values - lv.background_dn)
        worst = max(worst, float(np.abs(values - w).max()))
    assert worst <= 1e-13


def test_newton_centroid_equals_the_numpy_centroid():
    """300 noisy blobs in 11 x 11 windows, subpixel starts +-1 px: one step with the gain
    from the variance and three with a fixed gain agree with centroid.newton_centroid to
    <= 1e-13 px in (x, y) and relative 1e-13 in flux and variance (measured 2.9e-15 px,
    flux 6.2e-15 and variance 6.6e-16 relative)."""
    rng = np.random.default_rng(3)
    n, r = 300, 5
    offsets = np.arange(-r, r + 1, dtype=np.float64)
    truth = rng.uniform(-1.0, 1.0, (n, 2))
    sigma = rng.uniform(1.0, 2.0, n)
    o = offsets[None, :] - truth[:, :, None]  # (n, 2, k)
    g = np.exp(-0.5 * (o / sigma[:, None, None]) ** 2)
    signal = rng.uniform(50, 200, n)[:, None, None] * g[:, 1, :, None] * g[:, 0, None, :]
    signal += rng.normal(0.0, 2.0, signal.shape)
    start = truth + rng.uniform(-0.5, 0.5, (n, 2))
    sigma_w = rng.uniform(1.0, 1.6, n)
    gain = rng.uniform(1.0, 3.0, n)
    scratch = np.empty((4, 2 * r + 1))
    for steps, use_gain in ((1, False), (3, True)):
        xy, flux, var = np_centroid.newton_centroid(signal, offsets, start, sigma_w, steps,
                                                    gain if use_gain else None)
        for i in range(n):
            x, y, f, v = newton_centroid(signal[i], 0, 0, 2 * r + 1, start[i, 0], start[i, 1],
                                         sigma_w[i], steps, gain[i] if use_gain else -1.0,
                                         scratch)
            assert abs(x - xy[i, 0]) <= 1e-13 and abs(y - xy[i, 1]) <= 1e-13
            assert abs(f - flux[i]) <= 1e-13 * abs(flux[i])
            if not use_gain:
                assert abs(v - var[i]) <= 1e-13 * abs(var[i])


def test_blob_sigma_equals_the_numpy_blob_sigma():
    """Weighted variances from -1 to 4 px^2 (the unusable ones too: s^2 <= 0, var at or
    above sigma_w^2, NaN) and weights 1-2 px: equal to centroid.blob_sigma bit for bit
    (the same IEEE operations)."""
    rng = np.random.default_rng(4)
    var = np.concatenate([rng.uniform(-1.0, 4.0, 2000), [np.nan, 0.0, 1.0, 2.25]])
    sigma_w = np.concatenate([rng.uniform(1.0, 2.0, 2000), [1.5, 1.5, 1.0, 1.5]])
    want = np_centroid.blob_sigma(var, sigma_w)
    got = np.array([blob_sigma(v, s) for v, s in zip(var, sigma_w, strict=True)])
    np.testing.assert_array_equal(got, want)


def test_bright_moments_equal_window_moments(scene):
    """Every blob's 11 x 11 window of the scene: the area, peak and saturation of the
    bright pixels equal centroid_windows' arithmetic exactly, the roundness agrees with
    centroid.window_moments to <= 1e-13 (measured 0: the same sums)."""
    img, lv, _, uv = scene
    values, valid = gather_windows(img, np.rint(uv).astype(int), 5)
    signal = (values - lv.background_dn) * valid
    bright = valid & (values > lv.threshold_dn)
    offsets = np.arange(-5, 6, dtype=np.float64)
    _, _, roundness = window_moments(np.maximum(signal, 0.0) * bright, offsets)
    n_saturated = 0
    for i in range(len(uv)):
        area, peak, saturated, rnd = bright_moments(values[i], signal[i], 0, 0, 11,
                                                    lv.threshold_dn, lv.saturation_dn)
        assert area == bright[i].sum() and peak == values[i].max()
        assert saturated == float((bright[i] & (values[i] >= lv.saturation_dn)).any())
        assert abs(rnd - roundness[i]) <= 1e-13
        n_saturated += saturated
    assert n_saturated == 2


def test_blob_centroid_equals_centroid_windows(scene):
    """The compiled centroid of each blob (every tile sent, so no imputation) against
    centroid.centroid_windows from the same peak pixel: centroids <= 1e-13 px apart
    (measured 0), area, peak, saturation and validity equal, roundness <= 1e-13
    (measured 0), sigma and amplitude relative <= 1e-13 (measured 4.4e-16, 2.9e-15)."""
    img, lv, _, uv = scene
    frame = object_frame_from_image("c", img, 0, 8, 8.0)  # every tile
    images = tile_images([frame])
    peaks = np.rint(uv).astype(int)
    blobs = centroid_windows([img], np.zeros(len(uv), int), peaks, [lv.background_dn],
                             [lv.threshold_dn], [lv.saturation_dn])
    cam = CameraPass(0, 8.0, lv.background_dn, lv.threshold_dn, lv.saturation_dn, False, 0)
    p = 31  # +-3 r: every window of the centroid inside
    known, unsent = np.empty((p, p)), np.empty((p, p), bool)
    values, signal = np.empty((p, p)), np.empty((p, p))
    newton = np.empty((4, 11))
    out = np.zeros(N_COLUMNS)
    worst = 0.0
    for i, (pu, pv) in enumerate(peaks):
        read_known(known, unsent, camera_pixels(images, 0), int(pu), int(pv))
        patch_pass(values, signal, known, unsent, cam, np.zeros((2, 1, p)))
        assert blob_centroid(out, values, signal, newton, cam, int(pu), int(pv), 11, 1.5, 2,
                             True)
        worst = max(worst, float(np.abs(out[[COL_U, COL_V]] - blobs.uv_px[i]).max()))
        assert out[COL_AREA] == blobs.area_px[i] and out[COL_PEAK] == blobs.peak_dn[i]
        assert out[COL_SATURATED] == bool(blobs.flags[i] & FLAG_SATURATED)
        assert out[COL_OK] == blobs.ok[i]
        assert abs(out[COL_ROUNDNESS] - blobs.roundness[i]) <= 1e-13
        assert out[COL_SIGMA] == pytest.approx(blobs.sigma_px[i], rel=1e-13)
        assert out[COL_AMPLITUDE] == pytest.approx(blobs.amplitude_dn[i], rel=1e-13)
    assert worst <= 1e-13
