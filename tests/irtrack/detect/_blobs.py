"""Hand-made test frames for the detection tests: pixel-integrated Gaussian blobs.

Blobs are rendered as synthetic_data.renderer does, with the renderer's default sensor:
background 8 DN, read noise 2 DN, shot noise 0.05 DN/e-, 8 bit.
"""

import math

import numpy as np
from scipy.special import erf

from irtrack.detect.centroid import centroid_crb_px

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


def nearest(truth, found):
    d = np.linalg.norm(truth[:, None, :] - found[None, :, :], axis=2)
    return d.min(axis=1), d.argmin(axis=1)


def grid_blobs(rng, n_side, spacing, jitter=True):
    g = (np.arange(n_side) + 1.0) * spacing
    uv = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    return uv + (rng.uniform(0, 1, uv.shape) if jitter else 0)


def blob_frame(shape, uv, sigma=1.5, peak=180.0, seed=0):
    """8-bit frame of pixel-integrated Gaussian blobs, background 8 DN, noise 2 DN."""
    rng = np.random.default_rng(seed)
    h, w = shape
    cols, rows = np.arange(w), np.arange(h)
    k = 1.0 / (math.sqrt(2.0) * sigma)
    signal = np.zeros(shape)
    for u, v in np.atleast_2d(uv):
        gx = 0.5 * (erf((cols + 0.5 - u) * k) - erf((cols - 0.5 - u) * k))
        gy = 0.5 * (erf((rows + 0.5 - v) * k) - erf((rows - 0.5 - v) * k))
        signal += peak * 2 * math.pi * sigma**2 * np.outer(gy, gx)
    img = 8.0 + signal + 2.0 * rng.standard_normal(shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
