"""Tile assembly: the signal and the sensor values of the grid tiles that blobs touch.

Every frame is built tile by tile on a fixed grid of t x t px tiles
(t = SensorModel.object_tile_px), whether it is sent whole or in object mode. A tile is
named by one int64 key, camera * tiles_per_camera + tile_row * tiles_x[camera] +
tile_col; keys sort by camera, then row, then column.

`TileGrid(sizes_px, tile_px, hot_pixels)` takes the sensors' sizes (n_cams, 2)
(width, height) [px] and the hot pixels of synthetic_data.noise_bank, and gives:
- `signal_tiles(cam, uv_px, flux_dn, sigma_px, optics, min_signal_dn)`: the noise-free
  signal of every tile a blob or hot pixel touches, (keys (n,) sorted, unique;
  signal (n, t, t) float32 [DN above background], row then column in the tile);
- `decode(keys)` -> (camera, tile row, tile col), each (n,) int64;
- `zero_beyond_sensor` (object tiles' pixels past the sensor's edge are 0) and
  `paste` (tiles onto a frame's background -> (height, width)).

The numba kernels make object mode's pixels: `object_tile_values` is `pixel_values`
of tiles fused with the threshold test (same float32 operations, bit for bit), and
`guard_ring` adds the 8 neighbours of every lit tile, from the noise bank's unlit
tiles where no blob touches them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from synthetic_data.noise_bank import NoiseBank
from synthetic_data.optics import Optics, psf_amplitude, psf_profiles
from synthetic_data.sensor_model import SensorModel


class TileGrid:
    """The tile grid of a rig's sensors and the hot pixels as tile pieces.

    Attributes:
        tile_px: tile edge t [px].
        sizes_px: (n_cams, 2) int64 (width, height) [px].
        tiles_x, tiles_y: (n_cams,) int64 grid size per camera [tiles].
        tiles_per_cam: key stride of one camera (the largest grid's tile count).
        exact: every sensor is a whole number of tiles.
    """

    def __init__(self, sizes_px: np.ndarray, tile_px: int, hot_pixels: list):
        t = self.tile_px = int(tile_px)
        self.sizes_px = np.asarray(sizes_px, dtype=np.int64)
        self.tiles_y = -(-self.sizes_px[:, 1] // t)
        self.tiles_x = -(-self.sizes_px[:, 0] // t)
        self.tiles_per_cam = int((self.tiles_y * self.tiles_x).max())
        self.exact = bool(np.all(self.sizes_px % t == 0))
        # a hot pixel is one tile piece: a one-hot row profile (its dark signal) x a
        # one-hot column profile
        hot_keys, hot_gx, hot_gy = [], [], []
        for i, (r, c, dn) in enumerate(hot_pixels):
            n_hot = len(r)
            hot_keys.append(i * self.tiles_per_cam + (r // t) * self.tiles_x[i] + c // t)
            gx = np.zeros((n_hot, t), np.float32)
            gy = np.zeros((n_hot, t), np.float32)
            gx[np.arange(n_hot), c % t] = 1.0
            gy[np.arange(n_hot), r % t] = dn
            hot_gx.append(gx)
            hot_gy.append(gy)
        self._hot_keys = np.concatenate(hot_keys).astype(np.int64)
        self._hot_gx = np.concatenate(hot_gx)  # (n_hot, t)
        self._hot_gy = np.concatenate(hot_gy)

    def decode(self, keys: np.ndarray):
        """Tile keys (n,) -> (camera, tile row, tile col), each (n,) int64."""
        cam = keys // self.tiles_per_cam
        ty, tx = np.divmod(keys - cam * self.tiles_per_cam, self.tiles_x[cam])
        return cam, ty, tx

    def signal_tiles(self, cam: np.ndarray, uv_px: np.ndarray, flux_dn: np.ndarray,
                     sigma_px: np.ndarray, optics: Optics, min_signal_dn: float = 0.0):
        """Noise-free signal of every grid tile a blob (or hot pixel) touches.

        cam (m,) camera of each blob; uv_px (m, n_substeps, 2) its centres over the
        exposure [px] (each sub-step draws 1 / n_substeps of the flux); flux_dn (m,)
        [DN]; sigma_px (m,) [px]. Returns (keys (n,) int64 sorted, unique; signal
        (n, t, t) float32 [DN]). A blob is drawn in its box of +-psf_radius around its
        sub-steps' centres, clipped to the sensor; a tile is the sum of separable
        pieces (row profile x column profile), one per blob, sub-step and hot pixel,
        added in a fixed order, so whole frames and object tiles share the same values
        bit for bit. Tiles whose signal is surely below `min_signal_dn` everywhere are
        left out (object mode: they cannot reach the threshold).
        """
        t = self.tile_px
        uv, flux, sigma = uv_px, flux_dn, sigma_px
        radius = optics.psf_radius_px(sigma)[:, None]
        lo = np.maximum(np.floor(uv.min(axis=1) + 0.5) - radius, 0).astype(np.int64)
        hi = np.minimum(np.floor(uv.max(axis=1) + 0.5) + radius,
                        self.sizes_px[cam] - 1).astype(np.int64)
        keep = np.all(lo <= hi, axis=1)  # the box meets the sensor
        if not np.all(keep):
            cam, uv, flux, sigma, lo, hi = (a[keep] for a in (cam, uv, flux, sigma, lo, hi))
        m, n_sub = uv.shape[:2]
        t_lo = lo // t
        n_t = hi // t - t_lo + 1  # (m, 2) tiles spanned along u, v
        k = int(n_t.max()) if m else 1
        kk = np.arange(k)
        valid = (kk[None, :, None] < n_t[:, 1, None, None]) & (
            kk[None, None, :] < n_t[:, 0, None, None])
        src, ti, tj = np.nonzero(valid)  # pieces: (blob, tile row, tile col)
        cs = cam[src]
        keys = np.concatenate([cs * self.tiles_per_cam + (t_lo[src, 1] + ti) * self.tiles_x[cs]
                               + t_lo[src, 0] + tj, self._hot_keys])
        # sort pieces by tile key, ties in piece order: one sort of key << b | index
        bits = max(int(len(keys)).bit_length(), 1)
        packed = np.sort((keys << bits) | np.arange(len(keys)))
        keys, order = packed >> bits, packed & ((1 << bits) - 1)
        if m:
            pix = (t_lo * t)[:, :, None] + np.arange(k * t)  # (m, 2, k t) window pixels
            inbox = ((pix >= lo[:, :, None]) & (pix <= hi[:, :, None])).astype(np.float32)
            amplitude = psf_amplitude(flux, sigma, n_sub)[:, None]
        profiles = []  # per sub-step: (column profiles gx, row profiles gy), (t, pieces)
        col_piece = src * k + tj  # row of the piece's profile in (m * k, t)
        row_piece = src * k + ti
        for q in range(n_sub if m else 1):
            if m:
                g = psf_profiles(pix, uv[:, q], sigma) * inbox  # (m, 2, k t)
                gx = g[:, 0].reshape(m * k, t).take(col_piece, axis=0)  # (pieces, t)
                gy = (g[:, 1] * amplitude).reshape(m * k, t).take(row_piece, axis=0)
            else:
                gx = gy = np.zeros((0, t), np.float32)
            hot_gy = self._hot_gy if q == 0 else np.zeros_like(self._hot_gy)
            profiles.append((np.ascontiguousarray(np.concatenate([gx, self._hot_gx]).take(
                order, axis=0).T), np.ascontiguousarray(np.concatenate([gy, hot_gy]).take(
                    order, axis=0).T)))
        new = np.concatenate([[True], keys[1:] != keys[:-1]])
        if min_signal_dn > 0 and len(keys):
            # drop tiles whose signal cannot reach min_signal: a piece is at most
            # max(row profile) * max(column profile), a tile at most the sum of its pieces
            bound = sum(gy.max(axis=0) * gx.max(axis=0) for gx, gy in profiles)
            group = np.cumsum(new) - 1
            tile_bound = np.bincount(group, weights=bound)
            keep = np.flatnonzero(tile_bound[group] >= min_signal_dn * (1.0 - 1e-5))
            keys, new = keys[keep], new[keep]
            profiles = [(gx.take(keep, axis=1), gy.take(keep, axis=1)) for gx, gy in profiles]
        tiles = None
        for gx, gy in profiles:  # fixed order: sums are bit-reproducible
            part = gy[:, None, :] * gx[None, :, :]  # (t, t, pieces): long inner loops
            tiles = part if tiles is None else tiles + part
        # tiles shared by several pieces (neighbouring blobs, hot pixels): sum in order
        if not np.all(new):
            first = np.flatnonzero(new)
            count = np.diff(np.append(first, len(keys)))
            total = tiles.take(first, axis=2)
            for extra in range(1, int(count.max())):
                g_more = np.flatnonzero(count > extra)
                total[:, :, g_more] += tiles.take(first[g_more] + extra, axis=2)
            tiles, keys = total, keys[first]
        return keys, np.ascontiguousarray(tiles.transpose(2, 0, 1))

    def zero_beyond_sensor(self, tiles: np.ndarray, cam: np.ndarray, ty: np.ndarray,
                           tx: np.ndarray) -> None:
        """Set the pixels of tiles (n, t, t) past their sensor's edge to 0, in place."""
        if self.exact:
            return
        t = self.tile_px
        tt = np.arange(t)
        off = ((((ty * t) + tt[:, None]) >= self.sizes_px[cam, 1])[:, None, :]
               | (((tx * t) + tt[:, None]) >= self.sizes_px[cam, 0])[None, :, :])
        tiles[off.transpose(2, 0, 1)] = 0

    def paste(self, camera: int, background: np.ndarray, ty: np.ndarray, tx: np.ndarray,
              values: np.ndarray) -> np.ndarray:
        """One camera's whole (height, width) frame: tiles (n, t, t) at (ty, tx) (n,)
        pasted in place on `background` (tiles_y t, tiles_x t), cut to the sensor."""
        t = self.tile_px
        w, h = (int(v) for v in self.sizes_px[camera])
        ny, nx = int(self.tiles_y[camera]), int(self.tiles_x[camera])
        background.reshape(ny, t, nx, t)[ty, :, tx, :] = values
        if background.shape != (h, w):
            return np.ascontiguousarray(background[:h, :w])
        return background


def object_tile_values(signal: np.ndarray, bank_tile: np.ndarray, noise: NoiseBank,
                       sensor: SensorModel, threshold_dn: float):
    """Sensor values of tiles and whether each reaches the threshold.

    signal (n, t, t) float32 [DN]; bank_tile (n,) int64 the noise-bank tile each draws
    (NoiseBank.bank_tile_index). Returns (values (n, t, t) sensor dtype, lit (n,) bool:
    the tile has a pixel >= threshold_dn). values == pixel_values(signal, z) bit for bit.
    """
    t = sensor.object_tile_px
    values = np.empty((len(signal), t, t), sensor.dtype)
    lit = _object_tile_values(
        signal, noise.z_tiles, bank_tile, np.float32(sensor.background_dn),
        np.float32(sensor.read_noise_dn * sensor.read_noise_dn),
        np.float32(sensor.gain_dn_per_electron), np.float32(sensor.max_dn),
        np.float32(threshold_dn), values)
    return values, lit


@njit(cache=True)
def _object_tile_values(signal, z_tiles, bank_tile, background, read2, gain, max_dn,
                        threshold, out):
    """`pixel_values` of tiles, fused with the threshold test; all levels float32 [DN].

    signal (n, t, t) float32; z_tiles (bank tiles, t * t) float32; bank_tile (n,) int64;
    out (n, t, t) <- the values. Returns lit (n,) bool.
    """
    n, t = signal.shape[0], signal.shape[1]
    lit = np.zeros(n, np.bool_)
    for i in range(n):
        zrow = z_tiles[bank_tile[i]]
        hit = False
        for a in range(t):
            for b in range(t):
                # value = clip(rint(background + S + sqrt(gain S + read^2) z), 0, max_dn)
                sig = signal[i, a, b]
                noise = sig * gain
                noise += read2
                noise = np.sqrt(noise)
                noise *= zrow[a * t + b]
                x = sig + background
                x += noise
                x = np.rint(x)
                x = max(x, np.float32(0.0))
                x = min(x, max_dn)
                out[i, a, b] = x
                hit |= x >= threshold
        lit[i] = hit
    return lit


def guard_ring(frame_index: int, keys: np.ndarray, lit: np.ndarray, values: np.ndarray,
               grid: TileGrid, noise: NoiseBank):
    """The lit tiles and their 8 neighbours on the sensor.

    keys (n,) sorted keys of every touched tile, lit (n,) bool, values (n, t, t) their
    sensor values in frame `frame_index`. Returns (keys (m,) sorted, values (m, t, t)):
    touched tiles keep theirs, the others (no signal) take the noise bank's unlit tile
    they draw in this frame.
    """
    return _guard_ring(keys, lit, values,
                       (grid.tiles_per_cam, grid.tiles_x, grid.tiles_y),
                       (noise.frame_offsets(frame_index), noise.tiles_y, noise.tiles_x,
                        noise.background_tiles))


@njit(cache=True)
def _guard_ring(keys, lit, tiles, grid, bank):
    """Keys (m,) sorted and values (m, t, t) of the lit tiles and their 8 neighbours.

    grid = (tiles_per_cam, tiles_x (n_cams,), tiles_y (n_cams,)); bank = (offsets
    (n_cams, 2) the frame's bank shift [tiles], bank tiles_y, bank tiles_x,
    background_tiles (bank tiles, t, t)).
    """
    tiles_per_cam, tiles_x, tiles_y = grid
    offsets, bank_tiles_y, bank_tiles_x, background_tiles = bank
    n_lit = 0
    for i in range(len(keys)):
        if lit[i]:
            n_lit += 1
    cand = np.empty(9 * n_lit, np.int64)
    m = 0
    for i in range(len(keys)):
        if not lit[i]:
            continue
        c = keys[i] // tiles_per_cam
        rest = keys[i] - c * tiles_per_cam
        ty = rest // tiles_x[c]
        tx = rest - ty * tiles_x[c]
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                y = ty + dy
                x = tx + dx
                if y >= 0 and x >= 0 and y < tiles_y[c] and x < tiles_x[c]:
                    cand[m] = c * tiles_per_cam + y * tiles_x[c] + x
                    m += 1
    cand = np.sort(cand[:m])
    n_ring = 0
    for i in range(m):
        if i == 0 or cand[i] != cand[i - 1]:
            cand[n_ring] = cand[i]
            n_ring += 1
    ring = cand[:n_ring].copy()
    t = tiles.shape[1]
    out = np.empty((n_ring, t, t), tiles.dtype)
    j = 0
    for i in range(n_ring):
        key = ring[i]
        while j < len(keys) and keys[j] < key:
            j += 1
        if j < len(keys) and keys[j] == key:
            for a in range(t):  # explicit loops: numba's slice copy is slower per tile
                for b in range(t):
                    out[i, a, b] = tiles[j, a, b]
        else:
            c = key // tiles_per_cam
            rest = key - c * tiles_per_cam
            ty = rest // tiles_x[c]
            tx = rest - ty * tiles_x[c]
            # the bank tile this sensor tile draws: NoiseBank.bank_tile_index
            b = ((ty + offsets[c, 0]) % bank_tiles_y * bank_tiles_x
                 + (tx + offsets[c, 1]) % bank_tiles_x)
            for a in range(t):
                for q in range(t):
                    out[i, a, q] = background_tiles[b, a, q]
    return ring, out
