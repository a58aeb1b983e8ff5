"""Subpixel centroids of blobs seeded at their peak pixels: the core every detector shares.

Takes images ((h, w) uint8/uint16 frames, pixels OpenCV (u, v) = (column, row), centre
of the top-left pixel at (0, 0)), an (n,) image index and (n, 2) int peak pixels (u, v)
[px] with per-image background, threshold and saturation levels [DN]; gives `Blobs`:
(n, 2) centroids [px], area [px], peak above background [DN], roundness, FLAG_* bits and
the blob's Gaussian sigma [px] and amplitude [DN].

The centroid (`centroid_windows`) is a Gaussian-windowed first moment iterated to its
fixed point (like SExtractor's XWIN), computed on background-subtracted grey levels,
never on the mask, with the weight's sigma matched to the blob's after one step and a
Newton gain 1 + s^2 / sigma_w^2, so two more steps converge (to ~1e-6 px): for a
symmetric blob it is unbiased, for a Gaussian blob it is the matched-filter estimate,
at the Cramer-Rao bound (`centroid_crb_px`) in the tests. It depends only on the image,
the peak pixel, the background and the threshold, so the full frame
(irtrack.detect.full_frame), object frames (irtrack.detect.object_frame) and tracking
windows (irtrack.detect.windows, irtrack.detect.tiles.tile_windows) give the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from irtrack.detect.levels import DetectorConfig
from irtrack.records.detections import FLAG_EDGE, FLAG_SATURATED

_GRIDS: dict[tuple[int, int], np.ndarray] = {}


def _grid(radius_px: int, width: int) -> np.ndarray:
    """(k, k) int64 flat-index offsets of a (2r+1)^2 window in an image of this width."""
    key = (radius_px, width)
    grid = _GRIDS.get(key)
    if grid is None:
        off = np.arange(-radius_px, radius_px + 1)
        grid = _GRIDS[key] = off[:, None] * width + off[None, :]
    return grid


def gather_windows(image: np.ndarray, centres_uv: np.ndarray, radius_px: int):
    """Square windows of one image around integer centres.

    Args:
        image: (h, w) uint8/uint16 (or float) frame.
        centres_uv: (n, 2) int window centres (u, v) [px].
        radius_px: half-size r; windows are (2r+1, 2r+1).
    Returns:
        values (n, 2r+1, 2r+1) float64 (0 outside the image) and valid (n, 2r+1, 2r+1)
        bool (False outside the image).
    """
    h, w = image.shape
    r = radius_px
    centres_uv = np.asarray(centres_uv, dtype=np.int64)
    u = centres_uv[:, 0]
    v = centres_uv[:, 1]
    if len(u):
        low, high = centres_uv.min(axis=0), centres_uv.max(axis=0)
        inside = low[0] >= r and low[1] >= r and high[0] < w - r and high[1] < h - r
    else:
        inside = True
    if inside:
        index = (v * w + u)[:, None, None] + _grid(r, w)
        values = image.reshape(-1).take(index).astype(np.float64)
        return values, np.ones(values.shape, dtype=bool)
    offsets = np.arange(-r, r + 1)
    cols = u[:, None] + offsets
    rows = v[:, None] + offsets
    col_ok = (cols >= 0) & (cols < w)
    row_ok = (rows >= 0) & (rows < h)
    flat_index = np.clip(rows, 0, h - 1)[:, :, None] * w + np.clip(cols, 0, w - 1)[:, None, :]
    values = image.reshape(-1)[flat_index].astype(np.float64)
    valid = row_ok[:, :, None] & col_ok[:, None, :]
    values[~valid] = 0.0
    return values, valid


class Patches:
    """Pixels of many images around many points, gathered once; windows cut from them.

    values (n, K, K) float64 (0 outside the image), valid (n, K, K) bool, origin (n, 2)
    int64 pixel (u, v) of element [0, 0]. `window(centres, r)` cuts (n, 2r+1, 2r+1)
    windows; rows whose window leaves the patch are gathered afresh from the images,
    so a window's pixels never depend on how the patch was placed.
    """

    def __init__(self, images, image_index, centres_uv, radius_px: int):
        self.images = images
        self.image_index = np.asarray(image_index, dtype=np.int64)
        centres_uv = np.asarray(centres_uv, dtype=np.int64).reshape(-1, 2)
        k = 2 * radius_px + 1
        n = len(centres_uv)
        self.values = np.empty((n, k, k))
        self.valid = np.empty((n, k, k), dtype=bool)
        for i, sl in _runs(self.image_index):
            self.values[sl], self.valid[sl] = gather_windows(images[i], centres_uv[sl],
                                                             radius_px)
        self.origin = centres_uv - radius_px
        self.size = k
        self.all_valid = bool(self.valid.all())

    def window(self, centres_uv: np.ndarray, radius_px: int, rows: np.ndarray | None = None):
        """(values, valid) of (2r+1)^2 windows at `centres_uv` (m, 2) of patch `rows` (m,)."""
        rows = np.arange(len(self.values)) if rows is None else rows
        k = 2 * radius_px + 1
        kk = self.size
        start = centres_uv - radius_px - self.origin[rows]
        fits = (start >= 0).all(axis=1) & (start <= kk - k).all(axis=1)
        start = np.clip(start, 0, kk - k)
        ar = np.arange(k)
        base = rows * (kk * kk) + start[:, 1] * kk + start[:, 0]
        index = base[:, None, None] + (ar[:, None] * kk + ar[None, :])[None]
        values = np.take(self.values, index)
        if self.all_valid:
            valid = np.ones(values.shape, dtype=bool)
        else:
            valid = np.take(self.valid, index)
        if not fits.all():
            for j in np.flatnonzero(~fits):
                img = self.images[self.image_index[rows[j]]]
                v, ok = gather_windows(img, centres_uv[j : j + 1], radius_px)
                values[j], valid[j] = v[0], ok[0]
        return values, valid


def _runs(index: np.ndarray):
    """(value, slice) of each run of equal values in a sorted int array; else masks."""
    if len(index) == 0:
        return []
    if np.all(index[1:] >= index[:-1]):
        edges = np.flatnonzero(np.diff(index)) + 1
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [len(index)]])
        return [(int(index[a]), slice(int(a), int(b))) for a, b in zip(starts, ends, strict=True)]
    return [(int(i), index == i) for i in np.unique(index)]


def window_moments(weight, offsets):
    """Mean offsets and roundness of (n, k, k) non-negative weights.

    Returns du, dv (n,) [px, NaN without weight], roundness (n,) sqrt(minor / major
    eigenvalue of the second moments), 1 when undefined.
    """
    ones = np.ones(weight.shape[1])
    pu = ones @ weight  # (n, k) along u
    pv = weight @ ones  # (n, k) along v
    total = pu.sum(axis=1)
    basis = np.stack([offsets, offsets * offsets], axis=1)  # (k, 2)
    mom_u = pu @ basis
    mom_v = pv @ basis
    cross = np.einsum("nvu,v,u->n", weight, offsets, offsets)
    with np.errstate(invalid="ignore", divide="ignore"):
        du, dv = mom_u[:, 0] / total, mom_v[:, 0] / total
        muu = mom_u[:, 1] / total - du * du
        mvv = mom_v[:, 1] / total - dv * dv
        muv = cross / total - du * dv
        half = 0.5 * (muu + mvv)
        disc = np.sqrt(np.maximum(0.25 * (muu - mvv) ** 2 + muv * muv, 0.0))
        roundness = np.sqrt(np.maximum(half - disc, 0.0) / (half + disc))
    return du, dv, np.where(np.isfinite(roundness), roundness, 1.0)


def newton_centroid(signal, offsets, xy, sigma_w, n_iterations, gain=None):
    """Gaussian-windowed centroid iterated to its fixed point (vectorised).

    signal: (n, k, k) background-subtracted grey levels (0 outside the image);
    offsets: (k,) pixel offsets of the window; xy: (n, 2) start (u, v) [px, window
    frame]; sigma_w: (n,) weight sigma [px]; gain: (n,) Newton gain, None = from the
    weighted variance at each step.
    Update (SExtractor XWIN with a per-blob Newton gain): with Gaussian weights w
    centred on (x, y), m = sum(w I d) / sum(w I) and the weighted variance v, the step is
    gain * m with gain = 1 / (1 - v / sigma_w^2) = 1 + s^2 / sigma_w^2 for a Gaussian
    blob of sigma s (v is then s^2 sigma_w^2 / (s^2 + sigma_w^2)): exact in one step.
    Returns xy (n, 2), the weighted flux sum(w I) (n,) and variance v [px^2] (n,).
    """
    inv2s2 = (0.5 / sigma_w**2)[:, None, None]
    flux = var = np.zeros(len(xy))
    for _ in range(n_iterations):
        o = offsets[None, None, :] - xy[:, :, None]  # (n, 2, k): [:, 0] along u, [:, 1] v
        wgt = np.exp(-inv2s2 * (o * o))
        # profile along u weighted by the v weights, and along v weighted by the u weights
        prof = np.stack([np.matmul(wgt[:, 1, None, :], signal)[:, 0],
                         np.matmul(signal, wgt[:, 0, :, None])[:, :, 0]], axis=1)
        a = wgt * prof  # (n, 2, k)
        ao = a * o
        flux = a[:, 0].sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            m = ao.sum(axis=2) / flux[:, None]
            if gain is None:
                var = 0.5 * ((ao * o).sum(axis=(1, 2)) / flux - (m * m).sum(axis=1))
                step = 1.0 / (1.0 - var * 2.0 * inv2s2[:, 0, 0])
                step = np.where(np.isfinite(step), np.clip(step, 1.0, 4.0), 1.0)
            else:
                step = gain
        xy = xy + step[:, None] * m
    return xy, flux, var


def blob_sigma(var, sigma_w):
    """Blob sigma [px] from the Gaussian-weighted variance v: s^2 = v sw^2 / (sw^2 - v),
    in [0.5, 3] (sigma_w where v is not usable)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        s2 = var * sigma_w**2 / (sigma_w**2 - var)
    s = np.sqrt(np.where((s2 > 0) & np.isfinite(s2), s2, sigma_w**2))
    return np.clip(s, 0.5, 3.0)


@dataclass(frozen=True, eq=False)
class Blobs:
    """Per-blob results of `centroid_windows` (all (n,) arrays, float64 unless said).

    uv_px (n, 2) centroids [px]; area_px bright pixels in the window; peak_dn maximum
    above background [DN]; roundness; flags uint8; ok bool (False: no signal, drop);
    sigma_px blob sigma seen by the windowed centroid [px]; amplitude_dn the matching
    Gaussian amplitude [DN].
    """

    uv_px: np.ndarray
    area_px: np.ndarray
    peak_dn: np.ndarray
    roundness: np.ndarray
    flags: np.ndarray
    ok: np.ndarray
    sigma_px: np.ndarray | None = None
    amplitude_dn: np.ndarray | None = None


PATCH_MARGIN_PX = 2  # re-centring room of a centroid patch beyond the window [px]


def centroid_windows(images, image_index, peaks_uv, background_dn, threshold_dn, saturation_dn,
                     config: DetectorConfig | None = None, patches: Patches | None = None,
                     rows: np.ndarray | None = None) -> Blobs:
    """Subpixel centroids of blobs seeded at their peak pixels, vectorised.

    Args:
        images: sequence of (h, w) uint8/uint16 frames (one per camera).
        image_index: (n,) int index into `images` of each blob.
        peaks_uv: (n, 2) int peak pixel (u, v) of each blob [px].
        background_dn, threshold_dn, saturation_dn: per image (len(images),) [DN].
        patches, rows: pixels already gathered around the blobs (row of each blob);
            default: gathered here. The result does not depend on them.
    Steps: window at the peak -> thresholded first moment -> window re-centred there
    -> Newton-windowed centroid (1 step at window_sigma_px, then n_iterations with
    the weight matched to the blob) -> re-centred once more where it moved > 0.5 px.
    """
    cfg = config or DetectorConfig()
    r = cfg.window_radius_px
    offsets = np.arange(-r, r + 1, dtype=np.float64)
    image_index = np.asarray(image_index, dtype=np.int64)
    peaks_uv = np.asarray(peaks_uv, dtype=np.int64).reshape(-1, 2)
    n = len(peaks_uv)
    if n == 0:
        z = np.zeros(0)
        return Blobs(np.zeros((0, 2)), z, z, z, np.zeros(0, np.uint8), np.zeros(0, bool))
    bg = np.asarray(background_dn, dtype=np.float64)[image_index][:, None, None]
    thr = np.asarray(threshold_dn, dtype=np.float64)[image_index][:, None, None]
    sat = np.asarray(saturation_dn, dtype=np.float64)[image_index][:, None, None]
    if patches is None:
        patches = Patches(images, image_index, peaks_uv, r + PATCH_MARGIN_PX)
        rows = np.arange(n)
    values, valid = patches.window(peaks_uv, r, rows)
    weight = (values - bg) * (values > thr)  # 0 outside the image: values = 0 there
    ones = np.ones(2 * r + 1)
    prof = np.stack([ones @ weight, weight @ ones], axis=1)  # (n, 2, k) along u, along v
    with np.errstate(invalid="ignore", divide="ignore"):
        first = np.nan_to_num(prof @ offsets / prof[:, 0].sum(axis=1)[:, None])
    centres = peaks_uv + np.rint(first).astype(np.int64)
    values, valid = patches.window(centres, r, rows)
    signal = (values - bg) * valid
    xy = peaks_uv + first - centres
    # one step with the configured weight measures the blob's sigma s; then the weight
    # sigma_w = s and the Newton gain 1 + s^2 / sigma_w^2
    sigma_w = np.full(n, float(cfg.window_sigma_px))
    xy, _, var = newton_centroid(signal, offsets, xy, sigma_w, 1)
    sigma_blob = blob_sigma(var, sigma_w)
    # the weight is capped at r / 3.5 so the window never truncates it (bias), and
    # kept >= 1 px (pixelation)
    sigma_w = np.clip(sigma_blob, 1.0, max(r / 3.5, 1.0))
    gain = 1.0 + (sigma_blob / sigma_w) ** 2
    xy, flux, _ = newton_centroid(signal, offsets, xy, sigma_w, cfg.n_iterations, gain)
    moved = np.isfinite(xy).all(axis=1) & (np.abs(xy) > 0.5).any(axis=1)
    if moved.any():
        shift = np.clip(np.rint(xy[moved]).astype(np.int64), -r, r)
        centres[moved] += shift
        v2, ok2 = patches.window(centres[moved], r, rows[moved])
        values[moved], valid[moved] = v2, ok2
        signal[moved] = (v2 - bg[moved]) * ok2
        xy2, f2, _ = newton_centroid(signal[moved], offsets, xy[moved] - shift,
                                     sigma_w[moved], cfg.n_iterations, gain[moved])
        xy[moved], flux[moved] = xy2, f2
    bright = valid & (values > thr)
    _, _, roundness = window_moments(np.maximum(signal, 0.0) * bright, offsets)
    uv = centres + xy
    area = bright.sum(axis=(1, 2)).astype(np.float64)
    peak = np.where(valid, values, -np.inf).max(axis=(1, 2)) - bg[:, 0, 0]
    flags = np.where((bright & (values >= sat)).any(axis=(1, 2)), FLAG_SATURATED, 0)
    # Edge: the centroid closer to the border than 3 weight sigmas
    hw = np.array([img.shape for img in images], dtype=np.int64)[image_index]
    margin = math.ceil(3.0 * cfg.window_sigma_px)
    near_edge = ((uv < margin).any(axis=1) | (uv[:, 0] > hw[:, 1] - 1 - margin)
                 | (uv[:, 1] > hw[:, 0] - 1 - margin))
    flags = (flags | np.where(near_edge, FLAG_EDGE, 0)).astype(np.uint8)
    ok = np.isfinite(uv).all(axis=1) & (flux > 0) & (area > 0) & (np.abs(xy) <= r).all(axis=1)
    # weighted flux of a Gaussian blob A exp(-d^2 / 2 s^2): A 2 pi s^2 sw^2 / (s^2 + sw^2)
    amplitude = flux * (sigma_blob**2 + sigma_w**2) / (2.0 * math.pi * sigma_blob**2
                                                       * sigma_w**2)
    return Blobs(uv, area, peak, roundness, flags, ok, sigma_blob, amplitude)


def centroid_crb_px(sigma_px, peak_dn, read_noise_dn: float, gain_dn_per_electron: float,
                    quantisation: bool = True) -> np.ndarray:
    """Cramer-Rao bound of one centroid coordinate [px] of a pixel-integrated Gaussian blob.

    Args:
        sigma_px, peak_dn: (...,) blob sigma [px] and peak of its continuous profile
            above background [DN] (flux = peak 2 pi sigma^2).
        read_noise_dn: read-noise RMS [DN]; gain_dn_per_electron: shot-noise variance
            = gain * signal [DN^2]; quantisation adds 1/12 DN^2 per pixel.
    Returns (...,) the bound on the std of u (or v) for an unbiased estimator; the 2-D
    RMS bound is sqrt(2) times this. Evaluated at a blob centred 0.23 px off a pixel.
    """
    sigma = np.asarray(sigma_px, dtype=np.float64)
    peak = np.asarray(peak_dn, dtype=np.float64)
    grid = np.arange(-15, 16, dtype=np.float64)
    k = 1.0 / (math.sqrt(2.0) * sigma[..., None])
    x0 = 0.23
    erf_ = np.vectorize(math.erf)
    gx = 0.5 * (erf_((grid + 0.5 - x0) * k) - erf_((grid - 0.5 - x0) * k))
    gy = 0.5 * (erf_((grid + 0.5) * k) - erf_((grid - 0.5) * k))
    dgx = (np.exp(-(((grid - 0.5 - x0) * k) ** 2)) - np.exp(-(((grid + 0.5 - x0) * k) ** 2))
           ) * k / math.sqrt(math.pi)
    flux = (peak * 2.0 * math.pi * sigma**2)[..., None, None]
    signal = flux * gy[..., :, None] * gx[..., None, :]
    var = read_noise_dn**2 + gain_dn_per_electron * signal + (1.0 / 12.0 if quantisation else 0)
    fisher = ((flux * gy[..., :, None] * dgx[..., None, :]) ** 2 / var).sum(axis=(-2, -1))
    return 1.0 / np.sqrt(fisher)

