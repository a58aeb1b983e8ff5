"""The centroid core (irtrack.detect.centroid): Cramer-Rao bound, accuracy at the bound
and bias, on hand-made blobs through the full-frame search."""

import math

import numpy as np
import pytest

from irtrack.detect.centroid import centroid_crb_px
from irtrack.detect.full_frame import detect_image
from irtrack.detect.levels import DetectorConfig

from ._blobs import crb_px, grid_blobs, nearest, render


def test_cramer_rao_bound_closed_form():
    """Constant noise, wide blob: the bound tends to sqrt(2 noise^2 / (pi peak^2))."""
    got = centroid_crb_px(3.0, 100.0, 2.0, 0.0, quantisation=False)
    assert got == pytest.approx(math.sqrt(2 * 4.0 / (math.pi * 100.0**2)), rel=0.03)
    assert centroid_crb_px(1.5, 150.0, 2.0, 0.05) > centroid_crb_px(1.5, 150.0, 2.0, 0.0)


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
