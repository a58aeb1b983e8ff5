"""The renderer's parts: the noise bank, the tile grid and the numba tile kernels, each
against a plain numpy version of the same rule."""

import numpy as np
import pytest

from irtrack.records.errors import ConfigError
from synthetic_data.noise_bank import NoiseBank, wrapped_window
from synthetic_data.optics import Optics, psf_amplitude, psf_profiles
from synthetic_data.sensor_model import SensorModel, pixel_values
from synthetic_data.tiles import TileGrid, guard_ring, object_tile_values

SIZES = np.array([[200, 120], [84, 100]])  # two cameras, grids not multiples of 8


@pytest.fixture(scope="module")
def bank():
    return NoiseBank(SIZES, SensorModel(hot_pixels_per_megapixel=400.0), seed=7)


def test_wrapped_window_is_modular_indexing():
    bank = np.arange(7 * 9).reshape(7, 9)
    for oy, ox, h, w in ((0, 0, 7, 9), (5, 7, 7, 9), (6, 8, 3, 4), (3, 2, 14, 20)):
        rows = (oy + np.arange(h)) % 7
        cols = (ox + np.arange(w)) % 9
        np.testing.assert_array_equal(wrapped_window(bank, oy, ox, h, w), bank[np.ix_(rows, cols)])


def test_bank_shapes_offsets_and_background(bank):
    """The bank covers the largest sensor in whole tiles; shifts are whole tiles, the
    same for the same (camera, frame) and different across cameras and frames; the
    background is pixel_values(0, z) and its tile-major copy agrees."""
    t = 8
    assert (bank.tiles_y, bank.tiles_x) == (15, 25)  # 120 / 8, ceil(200 / 8)
    z = bank.z_tiles.reshape(15, 25, t, t).transpose(0, 2, 1, 3).reshape(120, 200)
    np.testing.assert_array_equal(bank.background, pixel_values(np.zeros_like(z), z,
                                                                SensorModel()))
    np.testing.assert_array_equal(
        bank.background_tiles, bank.background.reshape(15, t, 25, t).transpose(0, 2, 1, 3)
        .reshape(-1, t, t))
    offsets = {bank.noise_offset(c, f) for c in (0, 1) for f in range(20)}
    assert all(oy % t == 0 and ox % t == 0 and 0 <= oy < 120 and 0 <= ox < 200
               for oy, ox in offsets)
    assert len(offsets) > 30  # 40 (camera, frame) pairs, nearly all different
    assert bank.noise_offset(1, 5) == NoiseBank(SIZES, SensorModel(), 7).noise_offset(1, 5)
    np.testing.assert_array_equal(bank.frame_offsets(5) * t, [bank.noise_offset(0, 5),
                                                              bank.noise_offset(1, 5)])
    oy, ox = bank.noise_offset(1, 5)
    win = bank.background_window(1, 5, 100, 84)
    np.testing.assert_array_equal(win, wrapped_window(bank.background, oy, ox, 100, 84))
    cam, ty, tx = np.array([1, 1]), np.array([0, 12]), np.array([0, 10])
    b = bank.bank_tile_index(5, cam, ty, tx)  # the bank tile == the window's block
    for k in range(2):
        tile = bank.background_tiles[b[k]]
        np.testing.assert_array_equal(
            tile, wrapped_window(bank.background, oy + ty[k] * t, ox + tx[k] * t, t, t))


def test_hot_pixels_are_fixed_distinct_and_in_range(bank):
    for (w, h), (r, c, dn) in zip(SIZES, bank.hot_pixels, strict=True):
        n = round(400.0 * w * h / 1e6)
        assert len(r) == n and len(set(zip(r, c, strict=True))) == n
        assert np.all((r < h) & (c < w)) and np.all((dn >= 20.0) & (dn <= 120.0))
    again = NoiseBank(SIZES, SensorModel(hot_pixels_per_megapixel=400.0), seed=7)
    np.testing.assert_array_equal(again.hot_pixels[1][2], bank.hot_pixels[1][2])


def test_min_signal_is_the_least_signal_that_can_reach_the_threshold(bank):
    """A pixel at the bank's largest draw reaches the threshold with 1e-4 more signal
    than min_signal_reaching, and not with 1e-4 less."""
    s = bank.sensor
    smin = bank.min_signal_reaching(s.threshold_dn)
    z = np.float32(bank.z_max)
    for scale, reaches in ((1 + 1e-4, True), (1 - 1e-4, False)):
        v = pixel_values(np.array([smin * scale]), np.array([z]), s)[0]
        assert (v >= s.threshold_dn) == reaches
    with pytest.raises(ConfigError, match="within the background noise"):
        bank.min_signal_reaching(14.0)


def test_object_tile_values_kernel_equals_pixel_values_and_the_threshold(bank):
    """The fused numba kernel == pixel_values of the same tiles bit for bit (8 and 12
    bits, saturation included), and lit == a pixel >= threshold."""
    rng = np.random.default_rng(0)
    for sensor in (SensorModel(), SensorModel(bit_depth=12, background_dn=128.0,
                                              read_noise_dn=8.0)):
        noise = NoiseBank(SIZES, sensor, seed=1)
        signal = (rng.exponential(30.0, (60, 8, 8)) * (rng.random((60, 1, 1)) < 0.5)
                  ).astype(np.float32)
        signal[0, 0, 0] = 5000.0  # saturates at 8 bits
        bank_tile = rng.integers(0, len(noise.z_tiles), 60)
        values, lit = object_tile_values(signal, bank_tile, noise, sensor, sensor.threshold_dn)
        z = noise.z_tiles[bank_tile].reshape(-1, 8, 8)
        want = pixel_values(signal, z, sensor)
        assert values.dtype == want.dtype
        np.testing.assert_array_equal(values, want)
        np.testing.assert_array_equal(lit, (want >= sensor.threshold_dn).any(axis=(1, 2)))
        assert 5 < lit.sum() < 55


def _guard_ring_numpy(keys, lit, values, grid, bank, frame):
    """The guard ring written plainly: every tile within one tile (8-neighbourhood) of a
    lit tile on its sensor; touched tiles keep their values, the others the bank's."""
    cam, ty, tx = grid.decode(keys[lit])
    ring = set()
    for c, y, x in zip(cam, ty, tx, strict=True):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if 0 <= y + dy < grid.tiles_y[c] and 0 <= x + dx < grid.tiles_x[c]:
                    ring.add(int(c * grid.tiles_per_cam + (y + dy) * grid.tiles_x[c] + x + dx))
    ring = np.array(sorted(ring), dtype=np.int64)
    c, y, x = grid.decode(ring)
    out = bank.background_tiles[bank.bank_tile_index(frame, c, y, x)].copy()
    touched = np.isin(ring, keys)
    out[touched] = values[np.searchsorted(keys, ring[touched])]
    return ring, out


def test_guard_ring_kernel_equals_its_numpy_twin(bank):
    """Random touched tiles on two sensors, some lit (corners and edges included): the
    numba ring == the plain version (keys and values)."""
    grid = TileGrid(SIZES, 8, bank.hot_pixels)
    rng = np.random.default_rng(3)
    n_all = grid.tiles_per_cam + int(grid.tiles_y[1] * grid.tiles_x[1])
    for frame in (0, 9):
        keys = np.unique(np.concatenate([
            rng.choice(int(grid.tiles_y[0] * grid.tiles_x[0]), 40, replace=False),
            grid.tiles_per_cam + rng.choice(int(grid.tiles_y[1] * grid.tiles_x[1]), 20,
                                            replace=False),
            [0, grid.tiles_per_cam - 1, n_all - 1]]))
        lit = rng.random(len(keys)) < 0.3
        lit[[0, -1]] = True
        values = rng.integers(0, 255, (len(keys), 8, 8)).astype(np.uint8)
        got_keys, got = guard_ring(frame, keys, lit, values, grid, bank)
        want_keys, want = _guard_ring_numpy(keys, lit, values, grid, bank, frame)
        np.testing.assert_array_equal(got_keys, want_keys)
        np.testing.assert_array_equal(got, want)


def test_signal_tiles_hold_the_blob_flux_and_the_hot_pixels():
    """One blob far from the edges: its tiles sum to its flux (4-sigma box: within
    1e-3); a hot pixel's tile holds its dark signal at its pixel; keys decode to the
    tiles under the blob; the sampled PSF is separable into psf_profiles x amplitude."""
    sensor = SensorModel(hot_pixels_per_megapixel=0.0)
    grid = TileGrid(SIZES, 8, [(np.array([3]), np.array([5]), np.array([50.0])),
                               (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))])
    optics = Optics.for_cameras(np.array([1000.0, 1000.0]), np.zeros((2, 2)), sensor)
    uv = np.array([[[100.3, 60.7]]])  # camera 0, one sub-step
    flux, sigma = np.array([2000.0]), np.array([1.3])
    keys, signal = grid.signal_tiles(np.array([0]), uv, flux, sigma, optics)
    cam, ty, tx = grid.decode(keys)
    blob = (ty > 0) & (tx > 0)
    assert np.all(cam == 0) and abs(signal[blob].sum() / 2000.0 - 1.0) < 1e-3
    hot = np.flatnonzero((ty == 0) & (tx == 0))
    assert len(hot) == 1 and signal[hot[0], 3, 5] == np.float32(50.0)
    assert np.count_nonzero(signal[hot[0]]) == 1
    # pixel (u, v) = (101, 60): the product of the two profiles, times the amplitude
    i = np.flatnonzero((ty == 7) & (tx == 12))[0]
    g = psf_profiles(np.array([[[101.0], [60.0]]]), uv[:, 0], sigma)[0, :, 0]
    want = np.float32(g[1] * psf_amplitude(flux, sigma, 1)[0]) * g[0]
    assert signal[i, 60 - 56, 101 - 96] == pytest.approx(want, rel=1e-6)
