"""The camera sensor, lens and LED photometry settings, and the sensor's response.

Takes the settings (keyword arguments, a dict or a TOML file; defaults give SPEC-like
frames) and gives:
- `SensorModel`: the frozen, validated settings (units in the attribute names: DN,
  px, mm, s, deg) with what follows from them (saturation level, pixel dtype, emission
  exponent, object-mode threshold) and `with_noise` for scaled noise;
- `pixel_values(signal_dn, z, sensor)`: the sensor's output for a signal [DN above
  background] and one standard-normal draw per pixel, element-wise over any shape,
  value = clip(round(background + S + sqrt(read^2 + gain * S) * z), 0, 2^bits - 1),
  as uint8 (8 bits) or uint16 (9..16 bits). Every rendered pixel goes through it (or
  through its fused twin in synthetic_data.tiles), so whole frames and object tiles
  agree bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from irtrack.records.errors import ConfigError
from irtrack.records.file_safety import load_toml
from irtrack.records.values import flag, number, numbers

SENSOR_FIX = "correct the sensor file (its keys: SensorModel's fields, as in a dataset.toml)"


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
        bad = []

        def check(name: str, **bounds) -> None:
            try:
                number(getattr(self, name), name, error=ConfigError, **bounds)
            except ConfigError as exc:
                bad.append(str(exc))

        check("bit_depth", integer=True, low=8, high=16)
        for name in ("background_dn", "read_noise_dn", "gain_dn_per_electron",
                     "hot_pixels_per_megapixel", "aperture_mm", "led_diameter_mm",
                     "led_flux_dn", "isotropic_fraction"):
            check(name, low=0)
        check("ghost_ratio", low=0, high=1)  # a reflection carries part of the LED's flux
        for name in ("psf_sigma_px", "focus_distance_mm", "exposure_s", "ghost_sigma_scale",
                     "psf_truncation_sigma", "visible_min_peak_dn"):
            check(name, above=0)
        check("led_intensity", low=0, high=1)
        check("led_half_power_deg", above=0, below=90)
        check("led_cone_half_angle_deg", above=0, high=180)
        check("object_tile_px", integer=True, low=2, high=64)
        try:
            hot = numbers(self.hot_pixel_dn, (2,), "hot_pixel_dn ([low, high] DN)",
                          error=ConfigError)
            object.__setattr__(self, "hot_pixel_dn", (float(hot[0]), float(hot[1])))
            if not 0.0 <= hot[0] <= hot[1]:
                bad.append(f"hot_pixel_dn: expected 0 <= low <= high, found"
                           f" {list(self.hot_pixel_dn)}")
        except ConfigError as exc:
            bad.append(str(exc))
        try:
            flag(self.object_guard_ring, "object_guard_ring", error=ConfigError)
        except ConfigError as exc:
            bad.append(str(exc))
        if not bad and self.object_threshold_dn is not None:
            check("object_threshold_dn", above=0, high=self.max_dn)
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
        """A model from a table of SensorModel keys; ConfigError names `where` and the keys."""
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: sensor must be a table of SensorModel keys, found"
                              f" {table!r:.60}; {SENSOR_FIX}")
        known = {f.name for f in fields(SensorModel)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown sensor key(s) {unknown}; known: {sorted(known)}")
        try:
            return SensorModel(**table)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}; {SENSOR_FIX}") from None

    @staticmethod
    def load(path: str | Path) -> SensorModel:
        """Read a TOML file whose top level (or [sensor] table) holds SensorModel keys."""
        doc = load_toml(path, "sensor file", ConfigError,
                        fix="pass a TOML file of SensorModel keys (e.g. a dataset.toml)")
        return SensorModel.from_dict(doc.get("sensor", doc), where=str(path))


def pixel_values(signal_dn: np.ndarray, z: np.ndarray, sensor: SensorModel) -> np.ndarray:
    """The sensor's output for a signal and a standard-normal draw per pixel.

    value = clip(round(background + S + sqrt(read^2 + gain * S) * z), 0, max_dn).
    signal_dn (...) [DN above background], z (...) -> (...) sensor dtype, computed in
    float32. Every rendered pixel goes through this function or its fused twin
    `synthetic_data.tiles.object_tile_values` (the same float32 operations), so whole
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
