"""The seeded noise bank: every pixel's standard-normal draw, the background, hot pixels.

Noise is a deterministic function of (seed, camera, frame, pixel) that costs no random
draw per frame. `NoiseBank(sizes_px, sensor, seed)` takes the sensors' sizes
(n_cams, 2) (width, height) [px], the SensorModel (tile edge t = object_tile_px [px],
noise levels) and a seed (integer >= 0), and gives:
- `z_tiles` (bank tiles, t * t) float32: one bank of standard normals the size of the
  largest sensor rounded up to whole tiles, (hb, wb) = (tiles_y * t, tiles_x * t),
  stored tile by tile (each tile's t * t values contiguous, row-major);
- `background` (hb, wb) and `background_tiles` (bank tiles, t, t), sensor dtype: the
  bank's pixels without light, `pixel_values(0, z)`;
- a toroidal shift of the bank by whole tiles per (camera, frame), from a 64-bit
  splitmix hash: pixel (r, c) of camera k in frame f draws z[(r + oy) % hb,
  (c + ox) % wb] with (oy, ox) = `noise_offset(k, f)` [px]; `frame_offsets(f)` is the
  same for every camera in tiles, `bank_tile_index` the bank tile a sensor tile
  draws, `background_window` one frame's background by at most four block copies;
- `hot_pixels`: per camera (rows (k,), cols (k,), dark signal (k,) [DN]), fixed;
- `min_signal_reaching(threshold_dn)`: the least signal [DN] whose pixel can reach the
  threshold with any draw of the bank.
"""

from __future__ import annotations

import math

import numpy as np

from irtrack.records.errors import ConfigError
from synthetic_data.sensor_model import SensorModel, pixel_values

_MASK64 = (1 << 64) - 1


def mix64(x: int) -> int:
    """splitmix64 finaliser of a Python int (64-bit)."""
    x = (x + 0x9E3779B97F4A7C15) & _MASK64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK64
    return x ^ (x >> 31)


def wrapped_window(bank: np.ndarray, oy: int, ox: int, h: int, w: int) -> np.ndarray:
    """(h, w) copy of bank[(oy + r) % hb, (ox + c) % wb] by at most four block copies."""
    hb, wb = bank.shape
    out = np.empty((h, w), dtype=bank.dtype)
    r = 0
    while r < h:
        sr = (oy + r) % hb
        nr = min(h - r, hb - sr)
        c = 0
        while c < w:
            sc = (ox + c) % wb
            nc = min(w - c, wb - sc)
            out[r:r + nr, c:c + nc] = bank[sr:sr + nr, sc:sc + nc]
            c += nc
        r += nr
    return out


def _tile_major(image: np.ndarray, t: int) -> np.ndarray:
    """(ny t, nx t) -> (ny nx, t, t) copy: tile (i, j) at index i nx + j."""
    ny, nx = image.shape[0] // t, image.shape[1] // t
    return np.ascontiguousarray(image.reshape(ny, t, nx, t).transpose(0, 2, 1, 3)).reshape(
        -1, t, t)


def draw_hot_pixels(sizes_px: np.ndarray, sensor: SensorModel,
                    seq: np.random.SeedSequence) -> list:
    """Fixed hot pixels per camera: [(rows (k,), cols (k,) int64, dark signal (k,) [DN])].

    k = round(hot_pixels_per_megapixel * width * height / 1e6) distinct pixels, sorted
    by row then column, signal uniform in hot_pixel_dn. Camera i draws from child i of
    the i-th `seq.spawn(n_cams)` call (seq spawns anew for every camera).
    """
    n_cams = len(sizes_px)
    hot = []
    for i, (w, h) in enumerate(sizes_px):
        rng = np.random.default_rng(seq.spawn(n_cams)[i])
        n_hot = int(round(sensor.hot_pixels_per_megapixel * w * h / 1e6))
        idx = np.sort(rng.choice(int(w * h), size=n_hot, replace=False))
        dn = rng.uniform(*sensor.hot_pixel_dn, n_hot)
        r, c = np.divmod(idx.astype(np.int64), int(w))
        hot.append((r, c, dn))
    return hot


class NoiseBank:
    """The noise of every camera and frame of one renderer (see the module docstring).

    Attributes:
        tile_px: t, the shift step and storage block [px].
        tiles_y, tiles_x: bank size in tiles.
        z_tiles: (tiles_y tiles_x, t * t) float32 standard normals.
        z_max: largest |z| in the bank (0 for a noise-free sensor).
        background: (tiles_y t, tiles_x t) sensor dtype, the unlit bank.
        background_tiles: (tiles_y tiles_x, t, t) the same, tile by tile.
        hot_pixels: per camera (rows, cols, dark signal [DN]).
    """

    def __init__(self, sizes_px: np.ndarray, sensor: SensorModel, seed: int):
        sizes_px = np.asarray(sizes_px, dtype=np.int64)
        self.sensor = sensor
        self.n_cams = len(sizes_px)
        root = np.random.SeedSequence([int(seed), 0x1A5])
        bank_seq, hot_seq, key_seq = root.spawn(3)
        t = self.tile_px = sensor.object_tile_px
        self.tiles_y = int(-(-sizes_px[:, 1].max() // t))
        self.tiles_x = int(-(-sizes_px[:, 0].max() // t))
        z = np.random.default_rng(bank_seq).standard_normal(
            (self.tiles_y * t, self.tiles_x * t), dtype=np.float32)
        noisy = sensor.read_noise_dn or sensor.gain_dn_per_electron
        self.z_max = float(np.abs(z).max()) if noisy else 0.0
        self.z_tiles = _tile_major(z, t).reshape(-1, t * t)
        self.background = pixel_values(np.zeros(z.shape, np.float32), z, sensor)
        self.background_tiles = _tile_major(self.background, t)
        del z
        key = int(key_seq.generate_state(2, np.uint64)[0])
        self._camera_keys = [mix64(mix64(key) ^ c) for c in range(self.n_cams)]
        self.hot_pixels = draw_hot_pixels(sizes_px, sensor, hot_seq)
        self._offsets_frame, self._offsets = -1, None  # `frame_offsets` of one frame

    def noise_offset(self, camera_index: int, frame_index: int) -> tuple[int, int]:
        """(row, col) shift [px] of the bank for one camera and frame, whole tiles:
        pixel (r, c) of the frame draws z[(r + row) % hb, (c + col) % wb]."""
        h = mix64(self._camera_keys[int(camera_index)] ^ int(frame_index))
        t = self.tile_px
        return int(h % self.tiles_y) * t, int((h >> 32) % self.tiles_x) * t

    def frame_offsets(self, frame_index: int) -> np.ndarray:
        """(n_cams, 2) int64 (row, col) shift of every camera in one frame [tiles]."""
        if self._offsets_frame != frame_index:  # kept for the last frame asked
            self._offsets = np.array([self.noise_offset(c, frame_index)
                                      for c in range(self.n_cams)], dtype=np.int64) // self.tile_px
            self._offsets_frame = frame_index
        return self._offsets

    def bank_tile_index(self, frame_index: int, cam: np.ndarray, tile_row: np.ndarray,
                        tile_col: np.ndarray) -> np.ndarray:
        """(n,) bank tile that sensor tile (tile_row, tile_col) of camera `cam` draws in a
        frame; all (n,) int64."""
        offsets = self.frame_offsets(frame_index)
        return ((tile_row + offsets[cam, 0]) % self.tiles_y * self.tiles_x
                + (tile_col + offsets[cam, 1]) % self.tiles_x)

    def background_window(self, camera_index: int, frame_index: int, h: int,
                          w: int) -> np.ndarray:
        """(h, w) unlit frame of one camera (h, w <= the bank's size) [sensor dtype]."""
        oy, ox = self.noise_offset(camera_index, frame_index)
        return wrapped_window(self.background, oy, ox, h, w)

    def min_signal_reaching(self, threshold_dn: float) -> float:
        """Smallest signal S [DN] whose pixel can reach `threshold_dn` with any bank draw.

        Solves background + S + z_max sqrt(read^2 + gain S) = threshold - 0.5 (rounding)
        for S and returns it lowered by 1e-9 (relative). Raises ConfigError if even an
        unlit pixel can reach the threshold.
        """
        s = self.sensor
        c = threshold_dn - 0.5 - s.background_dn
        g, r2, zm = s.gain_dn_per_electron, s.read_noise_dn ** 2, self.z_max
        if g == 0:
            smin = c - zm * math.sqrt(r2)
        else:
            q = 0.5 * (-g * zm + math.sqrt(g * g * zm * zm + 4.0 * (r2 + g * c)))
            smin = (q * q - r2) / g
        if smin <= 0:
            raise ConfigError(
                f"object threshold {threshold_dn:g} DN is within the background noise"
                f" (background {s.background_dn:g} DN + {zm:.1f} x {math.sqrt(r2):g} DN"
                " read noise reaches it); raise object_threshold_dn or lower the noise"
            )
        return smin * (1.0 - 1e-9)
