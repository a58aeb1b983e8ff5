"""LED photometry and the lens's point-spread function: how bright and how wide a blob is.

`Optics.for_cameras(focal_px, principal_px, sensor)` holds what the cameras' lenses and
the LEDs share (SensorModel settings, focal lengths (n_cams,) [px], principal points
(n_cams, 2) [px]) and gives, per camera and LED, from camera-frame positions
(n_cams, n_leds, 3) [mm]:
- `flux_dn`: total blob signal [DN] = led_flux_dn * led_intensity * (exposure / 1 ms)
  * (2000 mm / distance)^2 * cos(emission angle)^m, zero beyond the LED's cone and for
  an LED behind the camera; m = ln 0.5 / ln cos(half-power angle); LEDs without an
  axis send isotropic_fraction of the on-axis intensity everywhere;
- `sigma_px`: blob sigma [px], sigma^2 = psf_sigma^2 + (LED image diameter / 4)^2
  + (defocus blur-circle diameter / 4)^2 (a disc of diameter d has sigma d / 4), with
  LED image diameter f D_led / depth and blur circle f A |1 / depth - 1 / focus|: it
  grows with defocus and shrinks with distance as the LED's image does;
- `peak_dn`: noise-free peak above background [DN], flux / (2 pi sigma^2), lowered for
  a motion streak of length L by sqrt(2 pi) sigma / L erf(L / (2^1.5 sigma));
- `with_ghosts`: lens ghosts, a dimmer (ghost_ratio), wider (ghost_sigma_scale) copy
  of each blob at its point reflection 2 * principal point - uv.

The PSF is a Gaussian sampled at pixel centres and normalised to the flux, separable
into a row and a column profile: `psf_profiles` samples exp(-d^2 / (2 sigma^2)) at
offsets d [px], `psf_amplitude` gives the factor flux / (n_substeps 2 pi sigma^2) of
one exposure sub-step, `psf_radius_px` the half-width of the box it is drawn in. For
sigma >= 1 px the discrete centroid of the sampled blob is the projected point to
~1e-12 px, so the truth is exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import erf

from synthetic_data.sensor_model import SensorModel

# SensorModel.led_flux_dn is the flux at this distance [mm] per this exposure [s]
REFERENCE_DISTANCE_MM = 2000.0
REFERENCE_EXPOSURE_S = 1e-3


@dataclass(frozen=True, eq=False)
class Optics:
    """Photometry of one rig's cameras (build with `Optics.for_cameras`).

    Attributes:
        sensor: the SensorModel (the same for every camera).
        principal_px: (n_cams, 2) principal points (cx, cy) [px].
        led_px_mm: (n_cams, 1) LED image sigma times depth, f D_led / 4 [px mm].
        defocus_px: (n_cams, 1) blur-circle sigma per unit |1/depth - 1/focus|,
            f A / 4 [px mm].
        flux0_dn: on-axis flux at the reference distance for this exposure [DN].
        cos_cone: cosine of the cone's half-angle.
        emission_exponent: m of cos^m(emission angle).
    """

    sensor: SensorModel
    principal_px: np.ndarray
    led_px_mm: np.ndarray
    defocus_px: np.ndarray
    flux0_dn: float
    cos_cone: float
    emission_exponent: float

    @staticmethod
    def for_cameras(focal_px: np.ndarray, principal_px: np.ndarray,
                    sensor: SensorModel) -> Optics:
        """focal_px (n_cams,) mean of fx and fy [px], principal_px (n_cams, 2) [px]."""
        s = sensor
        focal = np.asarray(focal_px, dtype=np.float64)[:, None]  # (n_cams, 1)
        return Optics(
            sensor=s,
            principal_px=np.asarray(principal_px, dtype=np.float64),
            led_px_mm=0.25 * focal * s.led_diameter_mm,
            defocus_px=0.25 * focal * s.aperture_mm,
            flux0_dn=s.led_flux_dn * s.led_intensity * s.exposure_s / REFERENCE_EXPOSURE_S,
            cos_cone=math.cos(math.radians(s.led_cone_half_angle_deg)),
            emission_exponent=s.emission_exponent,
        )

    def flux_dn(self, points_camera_mm: np.ndarray, axes_camera: np.ndarray | None,
                in_front: np.ndarray) -> np.ndarray:
        """(n_cams, n_leds) total blob signal [DN].

        points_camera_mm (n_cams, n_leds, 3) LED positions in each camera frame [mm];
        axes_camera (n_cams, n_leds, 3) unit LED axes in each camera frame, or None for
        LEDs without an axis; in_front (n_cams, n_leds) bool (flux 0 where False).
        """
        xc = points_camera_mm
        dist = np.sqrt(np.einsum("cni,cni->cn", xc, xc))
        # inverse square: flux0 (d_ref / d)^2
        gain = self.flux0_dn * REFERENCE_DISTANCE_MM ** 2 / (dist * dist)
        if axes_camera is None:
            gain *= self.sensor.isotropic_fraction
        else:
            # emission angle: LED axis against the LED -> camera direction (-xc)
            cos_a = -np.einsum("cni,cni->cn", xc, axes_camera) / dist
            gain *= np.maximum(cos_a, 0.0) ** self.emission_exponent  # cos^m
            gain[cos_a < self.cos_cone] = 0.0
        return np.where(in_front, gain, 0.0)

    def sigma_px(self, depth_mm: np.ndarray, in_front: np.ndarray) -> np.ndarray:
        """(n_cams, n_leds) blob sigma [px] of LEDs at depth_mm (n_cams, n_leds) along
        each optical axis (NaN behind the camera, where sigma is the lens's psf_sigma)."""
        s = self.sensor
        inv_depth = 1.0 / depth_mm
        led_q = self.led_px_mm * inv_depth  # LED image diameter / 4
        defocus_q = self.defocus_px * np.abs(inv_depth - 1.0 / s.focus_distance_mm)
        # sigma^2 = psf^2 + (D_image / 4)^2 + (blur circle / 4)^2
        sigma = np.sqrt(s.psf_sigma_px ** 2 + led_q * led_q + defocus_q * defocus_q)
        sigma[~in_front] = s.psf_sigma_px
        return sigma

    @staticmethod
    def peak_dn(flux_dn: np.ndarray, sigma_px: np.ndarray,
                uv_substeps_px: np.ndarray) -> np.ndarray:
        """(n_cams, n_leds) noise-free blob peak above background [DN].

        flux_dn, sigma_px (n_cams, n_leds); uv_substeps_px (n_cams, n_substeps, n_leds,
        2) the blob centres over the exposure (a streak from the first to the last).
        """
        peak = flux_dn / (2.0 * np.pi * sigma_px * sigma_px)
        n_sub = uv_substeps_px.shape[1]
        if n_sub > 1:
            # n_sub evenly spread sub-steps cover a streak of L = |last - first| n / (n - 1)
            streak = (np.linalg.norm(uv_substeps_px[:, -1] - uv_substeps_px[:, 0], axis=-1)
                      * n_sub / (n_sub - 1))
            with np.errstate(invalid="ignore", divide="ignore"):
                # peak x sqrt(2 pi) sigma / L erf(L / (2^1.5 sigma))
                spread = (np.sqrt(2 * np.pi) * sigma_px / streak
                          * erf(streak / (2 ** 1.5 * sigma_px)))
            peak = np.where(streak > 1e-9, peak * spread, peak)
        return peak

    def with_ghosts(self, cam: np.ndarray, uv_px: np.ndarray, flux_dn: np.ndarray,
                    sigma_px: np.ndarray):
        """The blobs followed by their lens ghosts (unchanged when ghost_ratio is 0).

        cam (m,) camera index, uv_px (m, n_substeps, 2) [px], flux_dn (m,) [DN],
        sigma_px (m,) [px] -> the same four arrays with 2m rows.
        """
        s = self.sensor
        if s.ghost_ratio <= 0 or not len(cam):
            return cam, uv_px, flux_dn, sigma_px
        return (np.concatenate([cam, cam]),
                np.concatenate([uv_px, 2.0 * self.principal_px[cam][:, None, :] - uv_px]),
                np.concatenate([flux_dn, s.ghost_ratio * flux_dn]),
                np.concatenate([sigma_px, s.ghost_sigma_scale * sigma_px]))

    def psf_radius_px(self, sigma_px: np.ndarray) -> np.ndarray:
        """(m,) half-width [px] of the box a blob of sigma_px (m,) is drawn in:
        ceil(psf_truncation_sigma * sigma + 0.5)."""
        return np.ceil(self.sensor.psf_truncation_sigma * sigma_px + 0.5)


def psf_profiles(pixels_px: np.ndarray, centres_px: np.ndarray,
                 sigma_px: np.ndarray) -> np.ndarray:
    """exp(-(p - c)^2 / (2 sigma^2)) as float32: the PSF's 1-D profiles along u and v.

    pixels_px (m, 2, k) pixel centres along u (row 0) and v (row 1) [px], centres_px
    (m, 2) blob centres (u, v) [px], sigma_px (m,) [px] -> (m, 2, k) float32.
    """
    d = pixels_px - centres_px[:, :, None]
    neg_inv_2var = (-0.5 / (sigma_px * sigma_px))[:, None, None]
    return np.exp(d * d * neg_inv_2var).astype(np.float32)


def psf_amplitude(flux_dn: np.ndarray, sigma_px: np.ndarray, n_substeps: int) -> np.ndarray:
    """(m,) float32 flux / (n_substeps 2 pi sigma^2) [DN]: the factor of one exposure
    sub-step's profile product (row profile x column profile) that makes the blob sum
    to its flux."""
    return (flux_dn / (n_substeps * 2.0 * np.pi * sigma_px * sigma_px)).astype(np.float32)
