"""IR LED renderer: the frames a rig of IR mocap cameras would record.

One model, two outputs:
- `Renderer.render_grayscale` -> whole frames, (height, width) uint8 (uint16 above 8 bits);
- `Renderer.render_object` -> `ObjectFrame`s: only the `tile_px` x `tile_px` tiles of the
  fixed grid that hold a pixel >= the object threshold, like a camera in object mode.
A tile's pixels are bit-identical to the same pixels of the whole frame, so detection
on either gives the same centroids.

Per camera and LED (all vectorised over cameras x LEDs x exposure sub-steps):
- geometry: `Camera` projection (OpenCV model) of every sub-step position over the
  exposure; motion blur is the sum of the sub-step blobs;
- photometry: flux [DN] = led_flux_dn * intensity * (exposure / 1 ms)
  * (reference distance / distance)^2 * cos(emission angle)^m, zero outside the LED's
  cone (m from the half-power angle, m = ln 0.5 / ln cos(half-power angle));
- point-spread: a Gaussian sampled at pixel centres and normalised to the flux (for
  sigma >= 1 px its discrete centroid is the projected point to ~1e-12 px, so the
  truth is exact), sigma^2 = psf_sigma^2 + (LED image diameter / 4)^2
  + (defocus blur-circle diameter / 4)^2 (a disc of diameter d has sigma d / 4): it
  grows with defocus and shrinks with distance as the LED's image does;
- sensor: pixel value = round(background + S + sqrt(read^2 + gain * S) * z), clipped to
  [0, 2^bits - 1] (saturation), where S is the LED (+ ghost + hot-pixel) signal [DN],
  `gain` the shot-noise conversion [DN per electron] and z a standard normal from a
  noise bank (below); a few hot pixels (fixed per camera) add dark signal; optional lens
  ghosts (a dimmer, wider copy of each LED at its point reflection about the principal
  point, as internal lens reflections appear).

Noise is a deterministic function of (seed, camera, frame, pixel): z is read from one
precomputed bank of standard normals (the size of the largest sensor), shifted
toroidally by a per-(camera, frame) offset of whole tiles from a 64-bit hash. A frame
therefore costs one block copy of the precomputed background plus the tiles the LEDs
touch, never a full-frame random draw. Both outputs are built from the same tiles
(`object_tile_px` grid): the signal of a tile is a sum of separable pieces, the
pixels of a tile go through `pixel_values` once; whole frames paste every touched tile
on the background, object mode keeps the tiles that reach the threshold.

Motion blur: pass (n_substeps, n_leds, 3) positions evenly spread over the exposure;
each sub-step draws 1 / n_substeps of the flux (synthetic_data.dataset picks n_substeps
so that sub-steps are <= 0.2 px apart).

Arrays: uv_px (n_cams, n_leds, 2) OpenCV pixels (u, v) = (column, row), centre of the
top-left pixel at (0, 0); NaN marks an LED behind a camera.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
from numba import njit
from scipy.special import erf

from irtrack.camera import rotation_from_rodrigues
from irtrack.errors import ConfigError, ShapeError
from irtrack.frames import ObjectFrame
from irtrack.rig import Rig

_MASK64 = (1 << 64) - 1
REFERENCE_DISTANCE_MM = 2000.0
REFERENCE_EXPOSURE_S = 1e-3


# ---------------------------------------------------------------- sensor model


@dataclass(frozen=True)
class SensorModel:
    """Camera sensor, optics and LED photometry; defaults give the SPEC-like frames.

    Defaults, measured on the default rig and wing in the baseline pose: blob peaks
    104-228 DN above background (median 192; the dimmest are the far, oblique views
    of the side cameras), not saturated at the 20 % intensity; blob sigma 1.26-1.43 px;
    background 8 DN, read noise 2 DN RMS, shot noise 3.2 DN RMS at a 200 DN peak.

    Attributes:
        bit_depth: bits per pixel (8 -> uint8 frames, 9..16 -> uint16).
        background_dn: black level + ambient IR, mean of an unlit pixel [DN].
        read_noise_dn: read-noise RMS [DN].
        gain_dn_per_electron: conversion gain; shot-noise variance = gain * signal [DN^2].
        hot_pixels_per_megapixel: hot pixels per 10^6 pixels, fixed per camera.
        hot_pixel_dn: (low, high) dark signal of a hot pixel, uniform [DN].
        psf_sigma_px: Gaussian PSF sigma of the lens at best focus [px].
        aperture_mm: lens aperture diameter (defocus blur) [mm].
        focus_distance_mm: distance the lens is focused at [mm].
        led_diameter_mm: apparent diameter of the LED's emitting dome [mm].
        led_flux_dn: total signal of one LED at full power, on its axis, at 2000 mm, per
            1 ms of exposure [DN summed over the blob].
        led_intensity: LED power setting, fraction of full power (paper: ~20 %).
        led_half_power_deg: emission half-angle at which intensity halves [deg].
        led_cone_half_angle_deg: no light beyond this angle from the LED axis [deg].
        isotropic_fraction: LEDs without an axis (behind a diffuser, e.g. a wand's) send
            this fraction of an LED's on-axis intensity in every direction.
        exposure_s: exposure time [s].
        ghost_ratio: lens-ghost flux as a fraction of the LED's (0 = no ghosts).
        ghost_sigma_scale: ghost blob sigma / LED blob sigma.
        object_threshold_dn: object-mode threshold [DN]; tiles with a pixel >= it are
            sent. None -> max(40, background + 7 * read noise).
        object_tile_px: object-mode tile edge [px].
        object_guard_ring: object mode also sends the 8 neighbour tiles of every tile
            that reaches the threshold, so a tracking window (<= tile_px px around a
            lit pixel) lies in sent pixels and needs no imputation (~6x the tiles).
        visible_min_peak_dn: an LED counts as visible when its noise-free blob peak is at
            least this far above background [DN] (and its centroid is on the sensor).
        psf_truncation_sigma: blob patches extend this many sigma [-].
    """

    bit_depth: int = 8
    background_dn: float = 8.0
    read_noise_dn: float = 2.0
    gain_dn_per_electron: float = 0.05
    hot_pixels_per_megapixel: float = 3.0
    hot_pixel_dn: tuple[float, float] = (20.0, 120.0)
    psf_sigma_px: float = 1.1
    aperture_mm: float = 6.0
    focus_distance_mm: float = 2000.0
    led_diameter_mm: float = 2.5
    led_flux_dn: float = 23500.0
    led_intensity: float = 0.2
    led_half_power_deg: float = 60.0
    led_cone_half_angle_deg: float = 85.0
    isotropic_fraction: float = 0.5
    exposure_s: float = 0.5e-3
    ghost_ratio: float = 0.0
    ghost_sigma_scale: float = 1.4
    object_threshold_dn: float | None = None
    object_tile_px: int = 8
    object_guard_ring: bool = False
    visible_min_peak_dn: float = 40.0
    psf_truncation_sigma: float = 4.0

    def __post_init__(self):
        object.__setattr__(self, "hot_pixel_dn", tuple(float(v) for v in self.hot_pixel_dn))
        bad = []
        if int(self.bit_depth) != self.bit_depth or not 8 <= self.bit_depth <= 16:
            bad.append(f"bit_depth = {self.bit_depth!r} (use 8..16)")
        for name in ("background_dn", "read_noise_dn", "gain_dn_per_electron",
                     "hot_pixels_per_megapixel", "aperture_mm", "led_diameter_mm",
                     "led_flux_dn", "ghost_ratio", "isotropic_fraction"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                bad.append(f"{name} = {v!r} (use a finite value >= 0)")
        for name in ("psf_sigma_px", "focus_distance_mm", "exposure_s", "ghost_sigma_scale",
                     "psf_truncation_sigma", "visible_min_peak_dn"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                bad.append(f"{name} = {v!r} (use a finite value > 0)")
        if not 0.0 <= self.led_intensity <= 1.0:
            bad.append(f"led_intensity = {self.led_intensity!r} (a fraction in [0, 1])")
        if not 0.0 < self.led_half_power_deg < 90.0:
            bad.append(f"led_half_power_deg = {self.led_half_power_deg!r} (use 0 < a < 90)")
        if not 0.0 < self.led_cone_half_angle_deg <= 180.0:
            bad.append(f"led_cone_half_angle_deg = {self.led_cone_half_angle_deg!r}"
                       " (use 0 < a <= 180)")
        lo, hi = self.hot_pixel_dn
        if not 0.0 <= lo <= hi:
            bad.append(f"hot_pixel_dn = {self.hot_pixel_dn!r} (use 0 <= low <= high)")
        if not isinstance(self.object_guard_ring, bool):
            bad.append(f"object_guard_ring = {self.object_guard_ring!r} (use true or false)")
        if int(self.object_tile_px) != self.object_tile_px or not 2 <= self.object_tile_px <= 64:
            bad.append(f"object_tile_px = {self.object_tile_px!r} (use an integer 2..64)")
        if self.object_threshold_dn is not None and not (
                0 < self.object_threshold_dn <= self.max_dn):
            bad.append(f"object_threshold_dn = {self.object_threshold_dn!r}"
                       f" (use 0 < t <= {self.max_dn})")
        if bad:
            raise ConfigError("sensor model: " + "; ".join(bad))

    # -- derived
    @property
    def max_dn(self) -> int:
        """Saturation level 2^bits - 1 [DN]."""
        return (1 << int(self.bit_depth)) - 1

    @property
    def dtype(self) -> type:
        return np.uint8 if self.bit_depth == 8 else np.uint16

    @property
    def emission_exponent(self) -> float:
        """m of the cos^m(angle) emission pattern, from the half-power angle."""
        return math.log(0.5) / math.log(math.cos(math.radians(self.led_half_power_deg)))

    @property
    def threshold_dn(self) -> float:
        """The object-mode threshold in use [DN]."""
        if self.object_threshold_dn is not None:
            return float(self.object_threshold_dn)
        return float(max(40.0, math.ceil(self.background_dn + 7.0 * self.read_noise_dn)))

    def with_noise(self, scale: float) -> SensorModel:
        """Noise scaled by `scale` (read-noise and shot-noise RMS; 0 = noise-free, no
        hot pixels); scale 1 is this model."""
        scale = float(scale)
        if not (math.isfinite(scale) and scale >= 0):
            raise ConfigError(f"noise scale {scale!r}: use a number >= 0 (0 = noise-free)")
        return replace(
            self,
            read_noise_dn=self.read_noise_dn * scale,
            gain_dn_per_electron=self.gain_dn_per_electron * scale * scale,
            hot_pixels_per_megapixel=self.hot_pixels_per_megapixel if scale > 0 else 0.0,
        )

    # -- TOML
    def to_dict(self) -> dict:
        """A TOML-serialisable dict (None threshold written as the value in use)."""
        d = asdict(self)
        d["hot_pixel_dn"] = list(self.hot_pixel_dn)
        d["object_threshold_dn"] = self.threshold_dn
        return d

    @staticmethod
    def from_dict(table: dict, where: str = "sensor") -> SensorModel:
        known = {f.name for f in fields(SensorModel)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown sensor key(s) {unknown}; known: {sorted(known)}")
        try:
            return SensorModel(**table)
        except TypeError as exc:
            raise ConfigError(f"{where}: {exc}") from exc

    @staticmethod
    def load(path: str | Path) -> SensorModel:
        """Read a TOML file whose top level (or [sensor] table) holds SensorModel keys."""
        path = Path(path)
        try:
            with open(path, "rb") as f:
                doc = tomllib.load(f)
        except FileNotFoundError as exc:
            raise ConfigError(f"sensor file {path} does not exist") from exc
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"sensor file {path} is not valid TOML: {exc}") from exc
        return SensorModel.from_dict(doc.get("sensor", doc), where=str(path))


# ---------------------------------------------------------------- small pure helpers


def _mix64(x: int) -> int:
    """splitmix64 finaliser of a Python int (64-bit)."""
    x = (x + 0x9E3779B97F4A7C15) & _MASK64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK64
    return x ^ (x >> 31)


def pixel_values(signal_dn: np.ndarray, z: np.ndarray, sensor: SensorModel) -> np.ndarray:
    """The sensor's output for a signal and a standard-normal draw per pixel.

    value = clip(round(background + S + sqrt(read^2 + gain * S) * z), 0, max_dn).
    signal_dn (...) [DN above background], z (...) -> (...) sensor dtype, computed in
    float32. Every pixel of every output goes through this one function, so whole
    frames and object tiles agree bit for bit.
    """
    signal = np.asarray(signal_dn, dtype=np.float32)
    noise = signal * np.float32(sensor.gain_dn_per_electron)
    noise += np.float32(sensor.read_noise_dn * sensor.read_noise_dn)
    np.sqrt(noise, out=noise)
    noise *= z
    x = signal + np.float32(sensor.background_dn)
    x += noise
    np.rint(x, out=x)
    np.maximum(x, 0, out=x)
    np.minimum(x, sensor.max_dn, out=x)
    return x.astype(sensor.dtype)


@njit(cache=True)
def _object_tile_values(signal, z_tiles, bank_tile, background, read2, gain, max_dn,
                        threshold, out):
    """`pixel_values` of object-mode tiles, fused (same float32 operations, bit for bit).

    signal (n, t, t) float32 [DN]; z_tiles (bank tiles, t * t) float32; bank_tile (n,)
    int64; out (n, t, t) sensor dtype <- the values. Returns lit (n,) bool: the tile has
    a pixel >= threshold [DN].
    """
    n, t = signal.shape[0], signal.shape[1]
    lit = np.zeros(n, np.bool_)
    for i in range(n):
        zrow = z_tiles[bank_tile[i]]
        hit = False
        for a in range(t):
            for b in range(t):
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


@njit(cache=True)
def _guard_ring(keys, lit, tiles, tiles_per_cam, tiles_x, tiles_y, offsets, bank_tiles_x,
                bank_tiles_y, background_tiles):
    """Keys (m,) sorted and values (m, t, t) of the lit tiles and their 8 neighbours.

    keys (n,) sorted tile keys, lit (n,) bool, tiles (n, t, t) their values; tiles_x,
    tiles_y (n_cams,) grid size; offsets (n_cams, 2) the frame's bank shift [tiles];
    background_tiles (bank tiles, t, t). Neighbours without a key (no signal) take the
    bank's background tile.
    """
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
            for a in range(t):  # explicit loops: numba's slice copy costs ~0.1 us a tile
                for b in range(t):
                    out[i, a, b] = tiles[j, a, b]
        else:
            c = key // tiles_per_cam
            rest = key - c * tiles_per_cam
            ty = rest // tiles_x[c]
            tx = rest - ty * tiles_x[c]
            b = ((ty + offsets[c, 0]) % bank_tiles_y * bank_tiles_x
                 + (tx + offsets[c, 1]) % bank_tiles_x)
            for a in range(t):
                for q in range(t):
                    out[i, a, q] = background_tiles[b, a, q]
    return ring, out


# ---------------------------------------------------------------- truth


@dataclass(frozen=True, eq=False)
class RenderTruth:
    """What each camera sees of each LED in one frame (noise-free).

    Attributes:
        uv_px: (n_cams, n_leds, 2) centroid of the LED's noise-free blob (mean of the
            projected sub-exposure positions weighted by their flux; their plain mean
            where the LED sends no light) [px]; NaN if behind the camera.
        visible: (n_cams, n_leds) bool, the LED makes a blob on the sensor whose peak is
            >= visible_min_peak_dn above background.
        peak_dn: (n_cams, n_leds) noise-free blob peak above background (blob centred on
            a pixel, before saturation) [DN]: flux / (2 pi sigma^2), lowered for a motion
            streak of length L by sqrt(2 pi) sigma / L erf(L / (2^1.5 sigma)); 0 where no
            light.
        flux_dn: (n_cams, n_leds) total blob signal [DN].
        sigma_px: (n_cams, n_leds) blob sigma [px].
        depth_mm: (n_cams, n_leds) LED depth along each optical axis [mm].
    """

    uv_px: np.ndarray
    visible: np.ndarray
    peak_dn: np.ndarray
    flux_dn: np.ndarray
    sigma_px: np.ndarray
    depth_mm: np.ndarray


# ---------------------------------------------------------------- renderer


class Renderer:
    """Renders a rig's frames of point-like IR LEDs.

    Args:
        rig: the cameras (any count >= 2, any resolutions).
        sensor: SensorModel (the same for every camera).
        seed: integer >= 0; noise, hot pixels and per-frame noise offsets derive from it.

    Building a renderer draws the noise bank (one standard normal per pixel of the
    largest sensor, ~0.2 s for 2048 x 2048 with the background it implies); rendering
    then costs ~1-2 ms per whole 2048 x 2048 frame and ~1 ms per five-camera
    object-mode frame set on the busy 2-core development machine
    (benchmarks/bench_render.py).

    Attributes:
        hot_pixels: per camera, (rows (k,), cols (k,), dark signal (k,) [DN]).
    """

    def __init__(self, rig: Rig, sensor: SensorModel | None = None, seed: int = 0):
        if int(seed) != seed or seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, found {seed!r}")
        self.rig = rig
        self.sensor = SensorModel() if sensor is None else sensor
        self.seed = int(seed)
        s = self.sensor
        cams = rig.cameras
        self.n_cams = len(cams)
        self.sizes_px = np.array([c.size_px for c in cams], dtype=np.int64)  # (n, 2) w, h
        # stacked camera parameters for one vectorised projection
        R = np.stack([rotation_from_rodrigues(c.rvec) for c in cams])  # (n, 3, 3)
        self._Rt = np.ascontiguousarray(R.transpose(0, 2, 1))  # x_cam = X @ R^T + t
        self._t = np.stack([c.tvec_mm for c in cams])  # (n, 3)
        K = np.stack([c.matrix for c in cams])
        self._At = np.ascontiguousarray(K[:, :2, :2].transpose(0, 2, 1))  # [[fx, s], [0, fy]]^T
        self._pp = K[:, :2, 2].copy()  # (n, 2) principal points
        dist = np.stack([c.dist for c in cams])  # (n, 5)
        self._dist = tuple(dist[:, i, None] for i in range(5))  # each (n, 1)
        self._tangential = bool(np.any(dist[:, 2:4]))
        focal_px = 0.5 * (K[:, 0, 0] + K[:, 1, 1])[:, None]  # (n, 1)
        # blob sigma terms (Gaussian of a disc of diameter d: sigma = d / 4), times 1/depth:
        # LED image diameter f D_led / depth; defocus blur circle f A |1/depth - 1/focus|
        self._led_px_mm = 0.25 * focal_px * s.led_diameter_mm
        self._defocus_px = 0.25 * focal_px * s.aperture_mm
        self._uv_max = self.sizes_px[:, None, :] - 0.5  # (n, 1, 2)
        self._cos_cone = math.cos(math.radians(s.led_cone_half_angle_deg))
        self._m = s.emission_exponent
        self._flux0 = (s.led_flux_dn * s.led_intensity * s.exposure_s / REFERENCE_EXPOSURE_S)
        self._threshold = s.threshold_dn

        # noise bank: z, (hb, wb) float32 standard normals (the largest sensor rounded up
        # to whole tiles), kept tile-major for object mode (each tile's 64 values
        # contiguous), and the background frame it implies (signal 0), computed by the
        # same pixel_values(). Frames shift it by whole tiles.
        root = np.random.SeedSequence([self.seed, 0x1A5])
        bank_seq, hot_seq, key_seq = root.spawn(3)
        t = s.object_tile_px
        self._bank_tiles_y = int(-(-self.sizes_px[:, 1].max() // t))
        self._bank_tiles_x = int(-(-self.sizes_px[:, 0].max() // t))
        self._hb, self._wb = self._bank_tiles_y * t, self._bank_tiles_x * t
        z = np.random.default_rng(bank_seq).standard_normal((self._hb, self._wb),
                                                           dtype=np.float32)
        self._zmax = float(np.abs(z).max()) if s.read_noise_dn or s.gain_dn_per_electron else 0.0
        self._z_tiles = np.ascontiguousarray(
            z.reshape(self._bank_tiles_y, t, self._bank_tiles_x, t).transpose(0, 2, 1, 3)
        ).reshape(-1, t * t)  # (bank tiles, t * t)
        self._background = pixel_values(np.zeros(z.shape, np.float32), z, s)  # (hb, wb)
        self._background_tiles = np.ascontiguousarray(self._background.reshape(
            self._bank_tiles_y, t, self._bank_tiles_x, t).transpose(0, 2, 1, 3)).reshape(
                -1, t, t)  # (bank tiles, t, t): the guard ring's signal-free tiles
        del z
        key = int(key_seq.generate_state(2, np.uint64)[0])
        self._camera_keys = [_mix64(_mix64(key) ^ c) for c in range(self.n_cams)]
        self._signal_min = self._min_signal_above_threshold()
        self._offsets_frame, self._offsets = -1, None  # `_bank_tiles` cache of one frame

        # grid of object-mode tiles (the signal is always built tile by tile)
        self._tiles_y = -(-self.sizes_px[:, 1] // t)  # (n_cams,)
        self._tiles_x = -(-self.sizes_px[:, 0] // t)
        self._tiles_per_cam = int((self._tiles_y * self._tiles_x).max())
        self._grid_exact = bool(np.all(self.sizes_px % t == 0))

        # hot pixels: fixed per camera; (row, col) and dark signal [DN]; as tile pieces
        # (a one-hot row profile x a one-hot column profile) with their tile keys
        self.hot_pixels = []
        hot_keys, hot_gx, hot_gy = [], [], []
        for i, (w, h) in enumerate(self.sizes_px):
            rng = np.random.default_rng(hot_seq.spawn(self.n_cams)[i])
            n_hot = int(round(s.hot_pixels_per_megapixel * w * h / 1e6))
            idx = np.sort(rng.choice(int(w * h), size=n_hot, replace=False))
            dn = rng.uniform(*s.hot_pixel_dn, n_hot)
            r, c = np.divmod(idx.astype(np.int64), int(w))
            self.hot_pixels.append((r, c, dn))
            hot_keys.append(i * self._tiles_per_cam + (r // t) * self._tiles_x[i] + c // t)
            gx = np.zeros((n_hot, t), np.float32)
            gy = np.zeros((n_hot, t), np.float32)
            gx[np.arange(n_hot), c % t] = 1.0
            gy[np.arange(n_hot), r % t] = dn
            hot_gx.append(gx)
            hot_gy.append(gy)
        self._hot_keys = np.concatenate(hot_keys).astype(np.int64)
        self._hot_gx = np.concatenate(hot_gx)  # (n_hot, t)
        self._hot_gy = np.concatenate(hot_gy)

    # ---------------------------------------------------------- noise indexing
    def noise_offset(self, camera_index: int, frame_index: int) -> tuple[int, int]:
        """(row, col) shift [px] of the noise bank for one camera and frame, whole tiles:
        pixel (r, c) of the frame draws z[(r + row) % hb, (c + col) % wb]."""
        h = _mix64(self._camera_keys[int(camera_index)] ^ int(frame_index))
        t = self.sensor.object_tile_px
        return int(h % self._bank_tiles_y) * t, int((h >> 32) % self._bank_tiles_x) * t

    def _min_signal_above_threshold(self) -> float:
        """Smallest signal S [DN] whose pixel can reach the threshold with any bank draw.

        Solves background + S + zmax sqrt(read^2 + gain S) = threshold - 0.5 (rounding).
        """
        s = self.sensor
        c = self._threshold - 0.5 - s.background_dn
        g, r2, zm = s.gain_dn_per_electron, s.read_noise_dn ** 2, self._zmax
        if g == 0:
            smin = c - zm * math.sqrt(r2)
        else:
            q = 0.5 * (-g * zm + math.sqrt(g * g * zm * zm + 4.0 * (r2 + g * c)))
            smin = (q * q - r2) / g
        if smin <= 0:
            raise ConfigError(
                f"object threshold {self._threshold:g} DN is within the background noise"
                f" (background {s.background_dn:g} DN + {zm:.1f} x {math.sqrt(r2):g} DN"
                " read noise reaches it); raise object_threshold_dn or lower the noise"
            )
        return smin * (1.0 - 1e-9)

    # ---------------------------------------------------------- geometry + photometry
    def _project(self, points: np.ndarray):
        """(s, n, 3) world [mm] -> uv (c, s, n, 2) [px], camera-frame points (c, s, n, 3)."""
        n_sub, n = points.shape[:2]
        xc = np.matmul(points.reshape(1, -1, 3), self._Rt) + self._t[:, None, :]
        z = xc[..., 2]
        inv = np.full_like(z, np.nan)  # behind or at the camera: NaN
        np.divide(1.0, z, out=inv, where=z > 0)
        xy = xc[..., :2] * inv[..., None]
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        k1, k2, p1, p2, k3 = self._dist
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xyd = xy * radial[..., None]
        if self._tangential:
            xyd[..., 0] += 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            xyd[..., 1] += p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        uv = np.matmul(xyd, self._At) + self._pp[:, None, :]
        return uv.reshape(self.n_cams, n_sub, n, 2), xc.reshape(self.n_cams, n_sub, n, 3)

    def _as_substeps(self, points_world_mm) -> np.ndarray:
        p = np.asarray(points_world_mm, dtype=np.float64)
        if p.ndim == 2:
            p = p[None]
        if p.ndim != 3 or p.shape[-1] != 3 or p.shape[0] < 1:
            raise ShapeError(
                "points_world_mm: expected shape (n_leds, 3) or (n_substeps, n_leds, 3)"
                f" but found {np.shape(points_world_mm)}"
            )
        return p

    def truth(self, points_world_mm: np.ndarray,
              led_normals_world: np.ndarray | None = None) -> RenderTruth:
        """Projected blobs of one frame without drawing them (see `RenderTruth`).

        points_world_mm: (n_leds, 3), or (n_substeps, n_leds, 3) positions sampled evenly
            over the exposure (motion blur) [mm].
        led_normals_world: (n_leds, 3) unit emission axes, or None for isotropic LEDs.
        """
        return self._truth(self._as_substeps(points_world_mm), led_normals_world)[0]

    def _truth(self, p: np.ndarray, normals):
        s = self.sensor
        n_sub, n_leds = p.shape[:2]
        uv_sub, xc_sub = self._project(p)  # (c, s, n, 2), (c, s, n, 3)
        xc = xc_sub[:, 0] if n_sub == 1 else xc_sub.mean(axis=1)  # (c, n, 3)
        dist = np.sqrt(np.einsum("cni,cni->cn", xc, xc))
        in_front = np.all(xc_sub[..., 2] > 0, axis=1) if n_sub > 1 else xc[..., 2] > 0
        gain = self._flux0 * REFERENCE_DISTANCE_MM ** 2 / (dist * dist)
        if normals is None:
            gain *= s.isotropic_fraction
        else:
            normals = np.asarray(normals, dtype=np.float64)
            if normals.shape != (n_leds, 3):
                raise ShapeError(f"led_normals_world: expected shape ({n_leds}, 3) but"
                                 f" found {normals.shape}")
            # emission angle: LED axis against the LED -> camera direction (-xc), camera frame
            cos_a = -np.einsum("cni,cni->cn", xc, np.matmul(normals, self._Rt)) / dist
            gain *= np.maximum(cos_a, 0.0) ** self._m
            gain[cos_a < self._cos_cone] = 0.0
        flux = np.where(in_front, gain, 0.0)
        depth = np.where(in_front, xc[..., 2], np.nan)
        inv_depth = 1.0 / depth  # depth > 0 or NaN
        led_q = self._led_px_mm * inv_depth
        defocus_q = self._defocus_px * np.abs(inv_depth - 1.0 / s.focus_distance_mm)
        sigma = np.sqrt(s.psf_sigma_px ** 2 + led_q * led_q + defocus_q * defocus_q)
        sigma[~in_front] = s.psf_sigma_px
        uv = uv_sub[:, 0] if n_sub == 1 else uv_sub.mean(axis=1)  # equal flux per sub-step
        peak = flux / (2.0 * np.pi * sigma * sigma)
        if n_sub > 1:  # a streak of length L: peak x sqrt(2 pi) sigma / L erf(L / (2^1.5 sigma))
            streak = np.linalg.norm(uv_sub[:, -1] - uv_sub[:, 0], axis=-1) * n_sub / (n_sub - 1)
            with np.errstate(invalid="ignore", divide="ignore"):
                spread = np.sqrt(2 * np.pi) * sigma / streak * erf(streak / (2 ** 1.5 * sigma))
            peak = np.where(streak > 1e-9, peak * spread, peak)
        on_sensor = np.all((uv >= -0.5) & (uv <= self._uv_max), axis=-1)  # NaN -> False
        visible = on_sensor & (peak >= s.visible_min_peak_dn)
        return RenderTruth(uv, visible, peak, flux, sigma, depth), uv_sub

    def _signal_tiles(self, truth: RenderTruth, uv_sub: np.ndarray, min_signal: float = 0.0):
        """Noise-free signal of every grid tile a blob (or hot pixel) touches.

        Returns (keys (n,) int64 sorted, unique; signal (n, t, t) float32 [DN], row then
        column within the tile) with key = camera * tiles_per_camera +
        tile_row * tiles_x + tile_col. A blob is a Gaussian sampled at pixel centres
        (its discrete centroid is the projected point to ~1e-12 px for sigma >= 1 px),
        normalised to its flux and truncated to a box of +-psf_truncation_sigma; a tile
        is the sum of separable pieces (row profile x column profile), one per blob,
        exposure sub-step and hot pixel, added in a fixed order, so whole frames and
        object tiles share the same values bit for bit. Tiles whose signal is surely
        below `min_signal` [DN] everywhere are left out (object mode: they cannot reach
        the threshold).
        """
        s = self.sensor
        t = s.object_tile_px
        cam, led = np.nonzero(truth.flux_dn > 0)
        uv = uv_sub.transpose(0, 2, 1, 3)[cam, led]  # (m, n_sub, 2)
        flux = truth.flux_dn[cam, led]
        sigma = truth.sigma_px[cam, led]
        if s.ghost_ratio > 0 and len(cam):
            uv = np.concatenate([uv, 2.0 * self._pp[cam][:, None, :] - uv])
            flux = np.concatenate([flux, s.ghost_ratio * flux])
            sigma = np.concatenate([sigma, s.ghost_sigma_scale * sigma])
            cam = np.concatenate([cam, cam])
        radius = np.ceil(s.psf_truncation_sigma * sigma + 0.5)[:, None]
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
        keys = np.concatenate([cs * self._tiles_per_cam + (t_lo[src, 1] + ti) * self._tiles_x[cs]
                               + t_lo[src, 0] + tj, self._hot_keys])
        # sort pieces by tile key, ties in piece order: one sort of key << b | index
        bits = max(int(len(keys)).bit_length(), 1)
        packed = np.sort((keys << bits) | np.arange(len(keys)))
        keys, order = packed >> bits, packed & ((1 << bits) - 1)
        if m:
            pix = (t_lo * t)[:, :, None] + np.arange(k * t)  # (m, 2, k t) window pixels
            inbox = ((pix >= lo[:, :, None]) & (pix <= hi[:, :, None])).astype(np.float32)
            neg_inv_2var = (-0.5 / (sigma * sigma))[:, None, None]
            norm = (flux / (n_sub * 2.0 * np.pi * sigma * sigma)).astype(np.float32)[:, None]
        profiles = []  # per sub-step: (column profiles gx, row profiles gy), (t, pieces)
        col_piece = src * k + tj  # row of the piece's profile in (m * k, t)
        row_piece = src * k + ti
        for q in range(n_sub if m else 1):
            if m:
                d = pix - uv[:, q, :, None]
                g = np.exp(d * d * neg_inv_2var).astype(np.float32) * inbox  # (m, 2, k t)
                gx = g[:, 0].reshape(m * k, t).take(col_piece, axis=0)  # (pieces, t)
                gy = (g[:, 1] * norm).reshape(m * k, t).take(row_piece, axis=0)
            else:
                gx = gy = np.zeros((0, t), np.float32)
            hot_gy = self._hot_gy if q == 0 else np.zeros_like(self._hot_gy)
            profiles.append((np.ascontiguousarray(np.concatenate([gx, self._hot_gx]).take(
                order, axis=0).T), np.ascontiguousarray(np.concatenate([gy, hot_gy]).take(
                    order, axis=0).T)))
        new = np.concatenate([[True], keys[1:] != keys[:-1]])
        if min_signal > 0 and len(keys):
            # drop tiles whose signal cannot reach min_signal: a piece is at most
            # max(row profile) * max(column profile), a tile at most the sum of its pieces
            bound = sum(gy.max(axis=0) * gx.max(axis=0) for gx, gy in profiles)
            group = np.cumsum(new) - 1
            tile_bound = np.bincount(group, weights=bound)
            keep = np.flatnonzero(tile_bound[group] >= min_signal * (1.0 - 1e-5))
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

    def _bank_tiles(self, frame_index: int, keys: np.ndarray):
        """(cam, tile row, tile col, noise-bank tile index) of tile keys (n,) in a frame."""
        t = self.sensor.object_tile_px
        cam_of = keys // self._tiles_per_cam
        ty, tx = np.divmod(keys - cam_of * self._tiles_per_cam, self._tiles_x[cam_of])
        if self._offsets_frame != frame_index:  # (n_cams, 2) bank shift [tiles], per frame
            self._offsets = np.array([self.noise_offset(c, frame_index)
                                      for c in range(self.n_cams)], dtype=np.int64) // t
            self._offsets_frame = frame_index
        offsets = self._offsets
        bank_tile = ((ty + offsets[cam_of, 0]) % self._bank_tiles_y * self._bank_tiles_x
                     + (tx + offsets[cam_of, 1]) % self._bank_tiles_x)
        return cam_of, ty, tx, bank_tile

    def _tile_pixels(self, frame_index: int, keys: np.ndarray, signal: np.ndarray):
        """Sensor values of tiles: (cam, tile row, tile col, (n, t, t) sensor dtype);
        signal (n, t, t) [DN]."""
        t = self.sensor.object_tile_px
        cam_of, ty, tx, bank_tile = self._bank_tiles(frame_index, keys)
        z = self._z_tiles.take(bank_tile, axis=0).reshape(-1, t, t)  # (n, t, t)
        values = pixel_values(signal, z, self.sensor)
        return cam_of, ty, tx, values

    # ---------------------------------------------------------- whole frames
    def render_grayscale(self, frame_index: int, points_world_mm: np.ndarray,
                         led_normals_world: np.ndarray | None = None
                         ) -> tuple[list[np.ndarray], RenderTruth]:
        """Whole frames of every camera.

        Args:
            frame_index: integer >= 0; selects the noise of this frame.
            points_world_mm: (n_leds, 3), or (n_substeps, n_leds, 3) positions sampled
                evenly over the exposure (motion blur) [mm].
            led_normals_world: (n_leds, 3) unit emission axes, None = isotropic.

        Returns:
            ([(height, width) uint8 (or uint16) per camera], RenderTruth).
        """
        frame_index = _check_frame(frame_index)
        truth, uv_sub = self._truth(self._as_substeps(points_world_mm), led_normals_world)
        keys, signal = self._signal_tiles(truth, uv_sub)
        cam_of, ty, tx, values = self._tile_pixels(frame_index, keys, signal)
        t = self.sensor.object_tile_px
        bounds = np.searchsorted(cam_of, np.arange(self.n_cams + 1))
        images = []
        for c in range(self.n_cams):
            w, h = (int(v) for v in self.sizes_px[c])
            ny, nx = int(self._tiles_y[c]), int(self._tiles_x[c])
            oy, ox = self.noise_offset(c, frame_index)
            img = _wrapped_window(self._background, oy, ox, ny * t, nx * t)
            a, b = bounds[c], bounds[c + 1]
            img.reshape(ny, t, nx, t)[ty[a:b], :, tx[a:b], :] = values[a:b]
            if img.shape != (h, w):
                img = np.ascontiguousarray(img[:h, :w])
            images.append(img)
        return images, truth

    # ---------------------------------------------------------- object mode
    def _object_values(self, frame_index, keys, signal):
        """(cam, tile row, tile col, (n, t, t) values, lit (n,) bool) of tiles, fused."""
        s = self.sensor
        t = s.object_tile_px
        cam_of, ty, tx, bank_tile = self._bank_tiles(frame_index, keys)
        tiles = np.empty((len(keys), t, t), s.dtype)
        lit = _object_tile_values(
            signal, self._z_tiles, bank_tile, np.float32(s.background_dn),
            np.float32(s.read_noise_dn * s.read_noise_dn), np.float32(s.gain_dn_per_electron),
            np.float32(s.max_dn), np.float32(self._threshold), tiles)
        return cam_of, ty, tx, tiles, lit

    def _with_guard_ring(self, frame_index, keys, signal):
        """The tiles reaching the threshold and their 8 neighbours on the sensor.

        keys (n,) sorted tile keys of every touched tile, signal (n, t, t) their signal.
        Returns (ring keys (m,) sorted, (m, t, t) values): touched tiles get theirs,
        the others (no signal) are the background bank's tiles of this frame.
        """
        tiles, lit = self._object_values(frame_index, keys, signal)[3:]
        return _guard_ring(keys, lit, tiles, self._tiles_per_cam, self._tiles_x,
                           self._tiles_y, self._offsets, self._bank_tiles_x,
                           self._bank_tiles_y, self._background_tiles)

    def render_object(self, frame_index: int, points_world_mm: np.ndarray,
                      led_normals_world: np.ndarray | None = None
                      ) -> tuple[list[ObjectFrame], RenderTruth]:
        """Object-mode frames of every camera: the grid tiles with a pixel >= threshold.

        Same arguments as `render_grayscale`; each tile equals the same block of the
        whole frame bit for bit (pixels beyond the sensor edge are 0). With
        `SensorModel.object_guard_ring` the 8 neighbours of every such tile are sent too
        (those no blob touches straight from the precomputed background, no signal).
        """
        frame_index = _check_frame(frame_index)
        truth, uv_sub = self._truth(self._as_substeps(points_world_mm), led_normals_world)
        s = self.sensor
        t = s.object_tile_px
        guard = s.object_guard_ring
        # with the guard ring every touched tile may be sent (as a lit tile's neighbour)
        keys, signal = self._signal_tiles(truth, uv_sub, 0.0 if guard else self._signal_min)
        if guard:
            keys, tiles = self._with_guard_ring(frame_index, keys, signal)  # (n, t, t)
            cam_of = keys // self._tiles_per_cam
            ty, tx = np.divmod(keys - cam_of * self._tiles_per_cam, self._tiles_x[cam_of])
        else:
            cam_of, ty, tx, tiles, lit = self._object_values(frame_index, keys, signal)
        if not self._grid_exact:  # pixels of edge tiles beyond the sensor are 0
            tt = np.arange(t)
            off = ((((ty * t) + tt[:, None]) >= self.sizes_px[cam_of, 1])[:, None, :]
                   | (((tx * t) + tt[:, None]) >= self.sizes_px[cam_of, 0])[None, :, :])
            tiles[off.transpose(2, 0, 1)] = 0
        if not guard:  # (lit before the edge zeroing: beyond the sensor is only noise)
            hit = np.flatnonzero(lit)
            tiles = tiles[hit]
            cam_of, ty, tx = cam_of[hit], ty[hit], tx[hit]
        origins = np.stack([tx * t, ty * t], axis=1).astype(np.int32)
        bounds = np.searchsorted(cam_of, np.arange(self.n_cams + 1))
        frames = []
        for c, cam in enumerate(self.rig.cameras):
            a, b = bounds[c], bounds[c + 1]
            frames.append(ObjectFrame(cam.name, cam.size_px, t, origins[a:b], tiles[a:b],
                                      s.background_dn))
        return frames, truth


def _check_frame(frame_index) -> int:
    if int(frame_index) != frame_index or frame_index < 0:
        raise ConfigError(f"frame_index must be an integer >= 0, found {frame_index!r}")
    return int(frame_index)


def _wrapped_window(bank: np.ndarray, oy: int, ox: int, h: int, w: int) -> np.ndarray:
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
