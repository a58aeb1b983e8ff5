"""Full-frame LED blob detection: threshold, morphology, blobs, subpixel centroids.

Pixels are OpenCV (u, v) = (column, row), centre of the top-left pixel at (0, 0);
images are indexed `image[v, u]`. Grey levels are DN (digital numbers) of a uint8
or uint16 sensor.

Pipeline of `detect_image` (Sun et al. 2022, Sec. II-B: threshold then opening /
closing, blob centroids):

1. background level and noise from a strided sample (median, clipped std) and an
   automatic threshold `background + max(threshold_sigma * noise, min_contrast)`,
   unless `DetectorConfig.threshold_dn` fixes it;
2. `cv2.threshold` + `cv2.findNonZero` on the even rows only (every 2 x 2 block
   has a pixel there): the sparse list of bright "seed" pixels;
3. opening with a 2 x 2 square, evaluated exactly on the seeds' neighbourhoods only:
   a pixel stays if one 2 x 2 block of bright pixels holds it, so hot pixels and
   noise excursions go, any LED blob of >= 2 x 2 pixels stays;
4. grouping of the opened pixels into blobs on a coarse grid of
   `cluster_cell_px` cells (8-connected cells): this is the closing, it joins
   fragments of one blob closer than a cell;
5. per blob the peak pixel (brightest opened pixel, first in raster order on
   ties) seeds the centroid (`centroid_windows`), computed on background-subtracted
   grey levels, never on the mask;
6. groups that reach beyond +-window_radius_px of their peak or are elongated
   (roundness below `merge_roundness`) take the careful path: 3 x 3 closing and
   connected components on a crop; a component with two local maxima, or elongated
   and fitted better by two LEDs than one (chi^2 test), is split by a multi-Gaussian
   fit (FLAG_MERGED | FLAG_SPLIT) or, when it cannot be, reported once FLAG_MERGED.

The centroid (`centroid_windows`) is a Gaussian-windowed first moment iterated to
its fixed point (like SExtractor's XWIN), with the weight's sigma matched to the
blob's after one step and a Newton gain 1 + s^2 / sigma_w^2, so two more steps
converge (to ~1e-6 px): for a symmetric blob it is unbiased, for a Gaussian blob it
is the matched-filter estimate, at the Cramer-Rao bound (`centroid_crb_px`) in the
tests. It depends only on the image, the peak pixel, the background and the
threshold, so tracking windows (irtrack.windows) and object-mode tiles give the
same numbers as the full frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import cv2
import numpy as np
from scipy.optimize import least_squares

from irtrack.detections import (
    FLAG_EDGE,
    FLAG_MERGED,
    FLAG_SATURATED,
    FLAG_SPLIT,
    Detections,
)
from irtrack.errors import ConfigError, FrameError
from irtrack.frames import ObjectFrame


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of blob detection (defaults suit 8-bit IR frames, blob sigma 1-2 px).

    Attributes:
        threshold_dn: fixed absolute threshold [DN]; a pixel is bright when its value
            is > threshold_dn. None = automatic from the background statistics.
        threshold_sigma: automatic threshold = background + threshold_sigma * noise ...
        min_contrast_dn: ... but at least background + min_contrast_dn [DN].
        background_dn: fixed background level [DN]; None = estimated per frame.
        window_radius_px: centroid window half-size [px] (window 2r+1 square); a blob
            reaching further from its peak takes the careful path.
        window_sigma_px: sigma of the Gaussian centroid weight of the first step [px];
            then the weight follows the blob's sigma (1 .. r / 3.5 px).
        n_iterations: Newton steps of the windowed centroid after the first.
        merge_roundness: blobs whose minor/major axis ratio is below this are
            checked for merged LEDs (two round LEDs 1.5 sigma apart give 0.8).
        split_merged: fit and split merged blobs (else report them once, flagged).
        max_split: most LEDs fitted in one merged blob.
        split_min_chi2: chi^2 gain (in residual variances) a two-LED fit needs over a
            one-LED fit to call a blob with one maximum merged.
        cluster_cell_px: grid cell size [px] grouping bright pixels into blobs.
        saturation_dn: grey level at which a pixel is saturated; None = dtype max.
        max_bright_fraction: a frame with more bright pixels than this fraction is
            refused (over-exposed or threshold too low) instead of giving a
            million blobs.
        max_blobs: most blobs accepted in one frame.
        background_stride_px: sampling stride of the background statistics [px].
        object_impute_rounds: object mode: times the pixels of unsent tiles next to a
            blob are filled from its model and the blob re-measured (0 = none, faster;
            2 brings object-mode centroids within ~0.02 px of the full frame's).
    """

    threshold_dn: float | None = None
    threshold_sigma: float = 6.0
    min_contrast_dn: float = 12.0
    background_dn: float | None = None
    window_radius_px: int = 5
    window_sigma_px: float = 1.5
    n_iterations: int = 2
    merge_roundness: float = 0.8
    split_merged: bool = True
    max_split: int = 4
    split_min_chi2: float = 40.0
    cluster_cell_px: int = 8
    saturation_dn: float | None = None
    max_bright_fraction: float = 0.1
    max_blobs: int = 5000
    background_stride_px: int = 16
    object_impute_rounds: int = 2

    def __post_init__(self):
        positive = ("threshold_sigma", "window_sigma_px", "max_bright_fraction", "split_min_chi2")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"DetectorConfig.{name} = {value!r}: expected a number > 0")
        ints = {"window_radius_px": 2, "n_iterations": 1, "max_split": 2,
                "cluster_cell_px": 2, "max_blobs": 1, "background_stride_px": 1,
                "object_impute_rounds": 0}
        for name, low in ints.items():
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ConfigError(f"DetectorConfig.{name} = {value!r}: expected an int >= {low}")
        if not 0.0 < self.merge_roundness <= 1.0:
            raise ConfigError(f"DetectorConfig.merge_roundness = {self.merge_roundness!r}:"
                              " expected 0 < value <= 1")
        if self.min_contrast_dn < 0:
            raise ConfigError(f"DetectorConfig.min_contrast_dn = {self.min_contrast_dn!r}:"
                              " expected >= 0")
        for name in ("threshold_dn", "background_dn", "saturation_dn"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, int | float)
                                          and math.isfinite(value)):
                raise ConfigError(f"DetectorConfig.{name} = {value!r}: expected a number or None")

    @staticmethod
    def from_dict(values: dict) -> DetectorConfig:
        """Config from a TOML table; unknown keys raise ConfigError naming them."""
        known = {f.name for f in fields(DetectorConfig)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"detector config: unknown key(s) {unknown}; known: {sorted(known)}")
        return DetectorConfig(**values)


@dataclass(frozen=True)
class Levels:
    """Grey levels of one frame [DN]: background, noise std, threshold, saturation.

    A pixel is bright when value > threshold_dn.
    """

    background_dn: float
    noise_dn: float
    threshold_dn: float
    saturation_dn: float


# ---------------------------------------------------------------- input checks


def check_image(image, camera: str = "?") -> np.ndarray:
    """Validate one grey frame: 2-D uint8/uint16, >= 8 x 8 -> C-contiguous array."""
    if not isinstance(image, np.ndarray):
        raise FrameError(f"camera '{camera}': expected a numpy array, found {type(image).__name__}")
    if image.dtype not in (np.uint8, np.uint16):
        raise FrameError(f"camera '{camera}': expected a uint8 or uint16 grey image, found dtype"
                         f" {image.dtype}; convert with image.astype(np.uint8) after scaling")
    if image.ndim != 2:
        raise FrameError(f"camera '{camera}': expected a 2-D (height, width) grey image, found"
                         f" shape {image.shape}; convert colour with cv2.cvtColor(..., "
                         "cv2.COLOR_BGR2GRAY)")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise FrameError(f"camera '{camera}': image {image.shape} is smaller than 8 x 8 px")
    return np.ascontiguousarray(image)


def _dtype_max(dtype) -> float:
    return float(np.iinfo(dtype).max)


def estimate_levels(image: np.ndarray, config: DetectorConfig | None = None,
                    camera: str = "?") -> Levels:
    """Background, noise and threshold of one frame from a strided pixel sample.

    Background = median of the sample; noise = std of the sample within
    +-max(4 * 1.4826 * MAD, 3) DN of it (LED pixels fall outside), so a few
    percent of bright pixels do not move either [DN].
    """
    cfg = config or DetectorConfig()
    image = check_image(image, camera)
    saturation = cfg.saturation_dn if cfg.saturation_dn is not None else _dtype_max(image.dtype)
    s = cfg.background_stride_px
    sample = image[s // 2 :: s, s // 2 :: s]
    if sample.size < 64:
        sample = image
    background, noise = _robust_background(sample)
    if cfg.background_dn is not None:
        background = float(cfg.background_dn)
    if cfg.threshold_dn is not None:
        threshold = float(cfg.threshold_dn)
    else:
        threshold = background + max(cfg.threshold_sigma * noise, cfg.min_contrast_dn)
    return Levels(background, noise, threshold, saturation)


def _robust_background(sample: np.ndarray) -> tuple[float, float]:
    """(median, clipped std) of a pixel sample [DN]."""
    values = sample.ravel()
    if values.dtype == np.uint8:
        hist = np.bincount(values, minlength=256).astype(np.float64)
        cdf = np.cumsum(hist)
        median = float(np.searchsorted(cdf, 0.5 * cdf[-1]))
        dev = np.abs(np.arange(256) - median)
        order = np.argsort(dev, kind="stable")
        mad = float(dev[order][np.searchsorted(np.cumsum(hist[order]), 0.5 * cdf[-1])])
        half = max(4.0 * 1.4826 * mad, 3.0)
        keep = dev <= half
        n = hist[keep].sum()
        levels = np.arange(256.0)[keep]
        mean = float((hist[keep] * levels).sum() / n)
        std = float(np.sqrt((hist[keep] * (levels - mean) ** 2).sum() / n))
        return median, std
    values = values.astype(np.float64)
    median = float(np.median(values))
    mad = float(np.median(np.abs(values - median)))
    half = max(4.0 * 1.4826 * mad, 3.0)
    core = values[np.abs(values - median) <= half]
    return median, float(core.std())


# ---------------------------------------------------------------- centroid core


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


def _newton_centroid(signal, offsets, xy, sigma_w, n_iterations, gain=None):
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


def _blob_sigma(var, sigma_w):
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
    xy, _, var = _newton_centroid(signal, offsets, xy, sigma_w, 1)
    sigma_blob = _blob_sigma(var, sigma_w)
    # the weight is capped at r / 3.5 so the window never truncates it (bias), and
    # kept >= 1 px (pixelation)
    sigma_w = np.clip(sigma_blob, 1.0, max(r / 3.5, 1.0))
    gain = 1.0 + (sigma_blob / sigma_w) ** 2
    xy, flux, _ = _newton_centroid(signal, offsets, xy, sigma_w, cfg.n_iterations, gain)
    moved = np.isfinite(xy).all(axis=1) & (np.abs(xy) > 0.5).any(axis=1)
    if moved.any():
        shift = np.clip(np.rint(xy[moved]).astype(np.int64), -r, r)
        centres[moved] += shift
        v2, ok2 = patches.window(centres[moved], r, rows[moved])
        values[moved], valid[moved] = v2, ok2
        signal[moved] = (v2 - bg[moved]) * ok2
        xy2, f2, _ = _newton_centroid(signal[moved], offsets, xy[moved] - shift,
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


# ---------------------------------------------------------------- bright pixels


def _bright_points(image: np.ndarray, levels: Levels, cfg: DetectorConfig, camera: str):
    """(m,) int64 linear indices v * w + u of the bright pixels that survive the 2 x 2
    opening, each once (not sorted).

    Every 2 x 2 block spans an even row, so the even rows alone (half the memory
    traffic) give a bright "seed" pixel of every block; an opened pixel is a seed or
    the pixel just above or below one in the same column. Each seed evaluates the
    opening exactly, on its 5 x 3 neighbourhood, for itself, the pixel below, and the
    pixel above unless that one belongs to the seed two rows up.
    """
    h, w = image.shape
    thr = math.floor(levels.threshold_dn)
    if thr >= _dtype_max(image.dtype):
        return np.zeros(0, np.int64)
    _, mask = cv2.threshold(image[::2], thr, 1, cv2.THRESH_BINARY)
    seeds = cv2.findNonZero(mask)
    if seeds is None:
        return np.zeros(0, np.int64)
    n_seeds = len(seeds)
    if 2 * n_seeds > cfg.max_bright_fraction * h * w:
        raise FrameError(
            f"camera '{camera}': {100.0 * 2 * n_seeds / (h * w):.1f} % of pixels are above the"
            f" threshold {levels.threshold_dn:.1f} DN (background {levels.background_dn:.1f} DN,"
            f" limit {100.0 * cfg.max_bright_fraction:.1f} %): the frame is over-exposed or the"
            " threshold too low; lower the exposure / LED intensity or set"
            " DetectorConfig.threshold_dn")
    seeds = seeds.reshape(-1, 2).astype(np.int64)
    u = seeds[:, 0:1]
    v = 2 * seeds[:, 1:2]
    rows = v + np.arange(-2, 3)  # (n, 5)
    cols = u + np.arange(-1, 2)  # (n, 3)
    index = np.clip(rows, 0, h - 1)[:, :, None] * w + np.clip(cols, 0, w - 1)[:, None, :]
    bright = image.reshape(-1)[index] > levels.threshold_dn  # (n, 5, 3)
    if (u < 1).any() or (u > w - 2).any() or (v < 2).any() or (v > h - 3).any():
        bright &= ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
    # blocks (rows i, i+1) x (cols j, j+1) holding column 1 (the seed's): j = 0 or 1
    pair = bright[:, :-1, :] & bright[:, 1:, :]  # (n, 4, 3) rows i, i+1 bright
    col_block = (pair[:, :, 0] & pair[:, :, 1]) | (pair[:, :, 1] & pair[:, :, 2])  # (n, 4)
    opened = col_block[:, :-1] | col_block[:, 1:]  # (n, 3): pixel above, seed, below
    opened[:, 0] &= ~bright[:, 0, 1]  # the pixel above is the seed two rows up's "below"
    lin = v * w + u  # (n, 1)
    return (lin + np.array([-w, 0, w]))[opened]


def opened_mask(bright: np.ndarray) -> np.ndarray:
    """2 x 2 opening of a bool (..., h, w) mask: union of the all-bright 2 x 2 blocks."""
    block = (bright[..., :-1, :-1] & bright[..., 1:, :-1]
             & bright[..., :-1, 1:] & bright[..., 1:, 1:])
    out = np.zeros_like(bright)
    out[..., :-1, :-1] |= block
    out[..., 1:, :-1] |= block
    out[..., :-1, 1:] |= block
    out[..., 1:, 1:] |= block
    return out


# ---------------------------------------------------------------- blob grouping


@dataclass
class _Group:
    """Blobs of one image on their way to centroids (internal)."""

    peaks: list  # (k, 2) int arrays of simple blobs' peak pixels
    extra: list  # finished observations (uv, area, peak, roundness, flags)


def _cluster_points(pts: np.ndarray, shape, cell: int) -> np.ndarray:
    """Group label (m,) of each opened pixel: 8-connected cells of a coarse grid.

    Connected components of the few occupied cells by label propagation with pointer
    jumping (a handful of rounds for LED-sized groups).
    """
    h, w = shape
    stride = (w + cell - 1) // cell + 1  # one empty column: no wrap between rows
    cell_id = (pts[:, 1] // cell) * stride + pts[:, 0] // cell
    ids, inverse = np.unique(cell_id, return_inverse=True)
    n = len(ids)
    if n == 1:
        return np.zeros(len(pts), np.int64)
    src, dst = [], []
    for off in (1, stride - 1, stride, stride + 1):
        q = ids + off
        pos = np.minimum(np.searchsorted(ids, q), n - 1)
        hit = ids[pos] == q
        src.append(np.flatnonzero(hit))
        dst.append(pos[hit])
    src = np.concatenate(src)
    dst = np.concatenate(dst)
    labels = np.arange(n)
    while len(src):
        low = np.minimum(labels[src], labels[dst])
        new = labels.copy()
        np.minimum.at(new, src, low)
        np.minimum.at(new, dst, low)
        new = new[new]
        if np.array_equal(new, labels):
            break
        labels = new
    return labels[inverse]


def _group_stats(pts, g, lab, background, lin):
    """Per-group peak index, bbox and roundness from sorted opened pixels."""
    order = np.lexsort((lin, -g, lab))  # raster order breaks ties
    lab_s = lab[order]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(lab_s)) + 1])
    u = pts[order, 0].astype(np.float64)
    v = pts[order, 1].astype(np.float64)
    wgt = np.maximum(g[order] - background, 0.0)
    peak_idx = order[starts]
    umin = np.minimum.reduceat(u, starts)
    umax = np.maximum.reduceat(u, starts)
    vmin = np.minimum.reduceat(v, starts)
    vmax = np.maximum.reduceat(v, starts)
    s0 = np.add.reduceat(wgt, starts)
    with np.errstate(invalid="ignore", divide="ignore"):
        mu = np.add.reduceat(wgt * u, starts) / s0
        mv = np.add.reduceat(wgt * v, starts) / s0
        uu = np.add.reduceat(wgt * u * u, starts) / s0 - mu * mu
        vv = np.add.reduceat(wgt * v * v, starts) / s0 - mv * mv
        uv = np.add.reduceat(wgt * u * v, starts) / s0 - mu * mv
        half = 0.5 * (uu + vv)
        disc = np.sqrt(np.maximum(0.25 * (uu - vv) ** 2 + uv**2, 0.0))
        roundness = np.where(half + disc > 0, np.sqrt(np.maximum(half - disc, 0) / (half + disc)),
                             1.0)
    return peak_idx, umin, umax, vmin, vmax, roundness, order, starts


def _careful(image, levels, cfg, box, cluster_uv, group: _Group):
    """One coarse group that is not a simple blob: closing, components, single or merged.

    box = (u0, v0, u1, v1) inclusive bbox of the group's opened pixels; cluster_uv
    (m, 2) those pixels. Only components holding one of them are taken (a crop may
    show a piece of a neighbouring group).
    """
    h, w = image.shape
    m = cfg.window_radius_px + 2
    r1 = cfg.window_radius_px  # a simple blob lies within +-r of its peak
    u0, v0 = max(int(box[0]) - m, 0), max(int(box[1]) - m, 0)
    u1, v1 = min(int(box[2]) + m, w - 1), min(int(box[3]) + m, h - 1)
    crop = image[v0 : v1 + 1, u0 : u1 + 1]
    opened = np.zeros(crop.shape, dtype=bool)
    opened[cluster_uv[:, 1] - v0, cluster_uv[:, 0] - u0] = True
    closed = cv2.morphologyEx(opened.astype(np.uint8), cv2.MORPH_CLOSE,
                              np.ones((3, 3), np.uint8))
    n_lab, labels = cv2.connectedComponents(closed, connectivity=8)
    values_crop = crop.astype(np.float64)
    for k in range(1, n_lab):
        comp = (labels == k) & opened
        if not comp.any():
            continue
        vv, uu = np.nonzero(comp)  # raster order
        values = values_crop[vv, uu]
        best = int(np.argmax(values))
        peak = np.array([uu[best] + u0, vv[best] + v0], dtype=np.int64)
        wgt = np.maximum(values - levels.background_dn, 0.0)
        fu, fv = uu + u0, vv + v0
        roundness, cu, cvv = _moments_roundness(fu, fv, wgt)
        maxima = _maxima(values_crop, labels == k, levels)
        fits = (fu.min() >= peak[0] - r1 and fu.max() <= peak[0] + r1
                and fv.min() >= peak[1] - r1 and fv.max() <= peak[1] + r1)
        verdict, centres = "single", None
        if roundness < cfg.merge_roundness or len(maxima) >= 2:
            maxima_uv = [(mu + u0, mv + v0, height) for mu, mv, height in maxima]
            verdict, centres = fit_gaussians(image, levels, fu, fv, wgt, maxima_uv, cfg)
        if verdict == "single" and fits:
            group.peaks.append(peak[None])
            continue
        flags = _blob_flags(image, levels, fu, fv, wgt)
        if verdict == "single":  # one big blob: grey-level first moment over the blob
            group.extra.append(((cu, cvv), float(len(fu)), float(wgt.max()), roundness, flags))
        elif verdict == "split" and cfg.split_merged:
            area = float(len(fu)) / len(centres)
            group.extra.extend(((cu_i, cv_i), area, amp, roundness,
                                flags | FLAG_MERGED | FLAG_SPLIT) for cu_i, cv_i, amp in centres)
        else:  # merged and not split: reported once, flagged, never silently
            group.extra.append(((cu, cvv), float(len(fu)), float(wgt.max()), roundness,
                                flags | FLAG_MERGED))


def _maxima(values, comp, levels):
    """Local maxima of a 3 x 3 box-smoothed crop inside one component.

    values: (h, w) float64 crop [DN]; comp: (h, w) bool component mask.
    Returns [(u, v, height_dn)] in crop pixels, highest first; plateaus count once;
    a secondary maximum counts when >= 25 % of the highest and separated from it
    by a dip below 90 % of its own height.
    """
    smooth = cv2.blur(values, (3, 3), borderType=cv2.BORDER_REPLICATE)
    dil = cv2.dilate(smooth, np.ones((3, 3), np.uint8))
    is_max = (smooth >= dil) & comp & (values > levels.threshold_dn)
    if not is_max.any():
        return []
    n, lab = cv2.connectedComponents(is_max.astype(np.uint8), connectivity=8)
    found = []
    for k in range(1, n):
        vv, uu = np.nonzero(lab == k)
        found.append((float(uu.mean()), float(vv.mean()),
                      float(smooth[vv[0], uu[0]] - levels.background_dn)))
    found.sort(key=lambda t: -t[2])
    top = found[0]
    keep = [top]
    for cand in found[1:]:
        if cand[2] < 0.25 * top[2]:
            continue
        ok = True
        for kept in keep:
            t = np.linspace(0.0, 1.0, 12)
            lu = kept[0] + t * (cand[0] - kept[0])
            lv = kept[1] + t * (cand[1] - kept[1])
            line = smooth[np.rint(lv).astype(int), np.rint(lu).astype(int)] - levels.background_dn
            if line.min() > 0.9 * cand[2] or math.hypot(cand[0] - kept[0],
                                                          cand[1] - kept[1]) < 2.0:
                ok = False
                break
        if ok:
            keep.append(cand)
    return keep


def _moments_roundness(u, v, wgt):
    """(roundness, mean u, mean v) of weighted pixels."""
    s = wgt.sum()
    if s <= 0:
        return 1.0, float(u.mean()), float(v.mean())
    mu, mv = (wgt * u).sum() / s, (wgt * v).sum() / s
    uu = (wgt * (u - mu) ** 2).sum() / s
    vv = (wgt * (v - mv) ** 2).sum() / s
    uv = (wgt * (u - mu) * (v - mv)).sum() / s
    half = 0.5 * (uu + vv)
    disc = math.sqrt(max(0.25 * (uu - vv) ** 2 + uv**2, 0.0))
    major = half + disc
    roundness = math.sqrt(max(half - disc, 0.0) / major) if major > 0 else 1.0
    return roundness, float(mu), float(mv)


def _blob_flags(image, levels, u, v, wgt) -> int:
    flags = 0
    if (u.min() == 0 or v.min() == 0 or u.max() == image.shape[1] - 1
            or v.max() == image.shape[0] - 1):
        flags |= FLAG_EDGE
    if (wgt + levels.background_dn >= levels.saturation_dn).any():
        flags |= FLAG_SATURATED
    return flags


def fit_gaussians(image, levels: Levels, u, v, wgt, maxima, config: DetectorConfig):
    """Decide whether a blob holds several LEDs, and split it by a multi-Gaussian fit.

    Args:
        image: (h, w) frame; u, v, wgt: (m,) pixels of the blob and their grey level
            above background [DN]; maxima: [(u, v, height_dn)] local maxima [px].
    Model: b + sum_i A_i exp(-|x - c_i|^2 / (2 s^2)) over the blob's bbox + 3 px,
    saturated pixels left out; k = number of maxima (<= max_split), or 2 starting at
    the moments +- the spread along the major axis when there is one maximum.
    Returns (verdict, centres): ("split", [(u_px, v_px, amplitude_dn)]) when the k-LED
    fit explains the blob better than one LED by more than `split_min_chi2` (chi^2 in
    units of the k-fit's residual variance) with amplitudes > half the threshold
    contrast and centres >= 1 sigma apart; ("single", None) when one LED explains it
    (one maximum only); ("merged", None) when it holds several LEDs but cannot be split.
    """
    h, w = image.shape
    u0, u1 = max(int(u.min()) - 3, 0), min(int(u.max()) + 3, w - 1)
    v0, v1 = max(int(v.min()) - 3, 0), min(int(v.max()) + 3, h - 1)
    patch = image[v0 : v1 + 1, u0 : u1 + 1].astype(np.float64)
    pv, pu = np.mgrid[v0 : v1 + 1, u0 : u1 + 1]
    use = patch < levels.saturation_dn
    several = len(maxima) >= 2
    fallback = ("merged", None) if several else ("single", None)
    if use.sum() < 16:
        return fallback
    x, y, z = pu[use].astype(np.float64), pv[use].astype(np.float64), patch[use]
    s_tot = wgt.sum()
    mu, mv = (wgt * u).sum() / s_tot, (wgt * v).sum() / s_tot
    cov = np.cov(np.stack([u, v]), aweights=np.maximum(wgt, 1e-9))
    evals, evecs = np.linalg.eigh(cov)
    sigma0 = float(np.clip(math.sqrt(max(evals[0], 0.25)), 0.7, 4.0))
    amp = float(wgt.max())
    if several:
        starts = [(m[0], m[1], m[2]) for m in maxima[: config.max_split]]
    else:
        half = math.sqrt(max(evals[1] - evals[0], 0.25))
        e = evecs[:, 1]
        starts = [(mu + half * e[0], mv + half * e[1], amp),
                  (mu - half * e[0], mv - half * e[1], amp)]
    box = (u0 - 1.0, v0 - 1.0, u1 + 1.0, v1 + 1.0)
    multi = _fit_k(x, y, z, levels.background_dn, sigma0, starts, box)
    if multi is None:
        return fallback
    p, cost_k = multi
    k = len(starts)
    s = p[1]
    centres = [(p[3 + 3 * i], p[4 + 3 * i], p[2 + 3 * i]) for i in range(k)]
    min_amp = 0.5 * (levels.threshold_dn - levels.background_dn)
    distinct = all(a >= min_amp for _, _, a in centres) and all(
        math.hypot(centres[i][0] - centres[j][0], centres[i][1] - centres[j][1]) >= s
        for i in range(k) for j in range(i + 1, k))
    if not distinct:
        return fallback
    if not several:
        single = _fit_k(x, y, z, levels.background_dn, sigma0, [(mu, mv, amp)], box)
        if single is not None:
            dof = max(len(z) - len(p), 1)
            residual_var = max(2.0 * cost_k / dof, 1e-12)
            if 2.0 * (single[1] - cost_k) / residual_var < config.split_min_chi2:
                return "single", None
    return "split", centres


def _fit_k(x, y, z, background, sigma0, starts, box):
    """Least-squares fit of len(starts) round Gaussians of one sigma + background.

    x, y, z: (m,) pixel coordinates [px] and grey levels [DN]; starts [(u, v, amp)];
    box (u0, v0, u1, v1) bounds of the centres. Returns (params, cost) or None;
    params = [b, s, A1, u1, v1, A2, ...], cost = 0.5 * sum(residual^2).
    """
    k = len(starts)
    p0 = [background, sigma0]
    for su, sv, a in starts:
        p0 += [max(a, 1.0), su, sv]
    lower = np.array([-np.inf, 0.3] + [0.0, box[0], box[1]] * k)
    upper = np.array([np.inf, 6.0] + [np.inf, box[2], box[3]] * k)
    p0 = np.clip(np.array(p0), lower + 1e-6, upper - 1e-6)

    def parts(p):
        inv = 0.5 / p[1] ** 2
        out = []
        for i in range(k):
            a, cu, cv = p[2 + 3 * i : 5 + 3 * i]
            d2 = (x - cu) ** 2 + (y - cv) ** 2
            out.append((a, cu, cv, d2, np.exp(-inv * d2)))
        return out

    def residual(p):
        model = np.full_like(z, p[0])
        for a, _, _, _, g in parts(p):
            model += a * g
        return model - z

    def jacobian(p):
        jac = np.zeros((len(z), len(p)))
        jac[:, 0] = 1.0
        s = p[1]
        for i, (a, cu, cv, d2, g) in enumerate(parts(p)):
            jac[:, 2 + 3 * i] = g
            jac[:, 3 + 3 * i] = a * g * (x - cu) / s**2
            jac[:, 4 + 3 * i] = a * g * (y - cv) / s**2
            jac[:, 1] += a * g * d2 / s**3
        return jac

    try:
        fit = least_squares(residual, p0, jac=jacobian, bounds=(lower, upper), method="trf",
                            x_scale="jac", max_nfev=200)
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not fit.success:
        return None
    return fit.x, float(fit.cost)


# ---------------------------------------------------------------- public API


def detect_image(image: np.ndarray, camera: str, config: DetectorConfig | None = None,
                 levels: Levels | None = None) -> Detections:
    """LED blobs of one grey frame -> Detections (subpixel centroids, flags).

    Args:
        image: (h, w) uint8 or uint16 frame, pixels (u, v) = (col, row).
        camera: camera name stored in the result.
        config: detector settings (defaults: DetectorConfig()).
        levels: background / threshold to use (default: estimated from this frame).
    Raises:
        FrameError: wrong dtype / shape, or an over-exposed frame (more than
            `max_bright_fraction` of its pixels bright) or more than `max_blobs` blobs.
    """
    cfg = config or DetectorConfig()
    image = check_image(image, camera)
    if levels is None:
        levels = estimate_levels(image, cfg, camera)
    if levels.background_dn >= levels.saturation_dn - cfg.min_contrast_dn:
        raise FrameError(f"camera '{camera}': background {levels.background_dn:.0f} DN is at"
                         f" saturation ({levels.saturation_dn:.0f} DN): the frame is"
                         " over-exposed (all white); lower the exposure / gain")
    group = detect_groups(image, levels, cfg, camera)
    return _finish([image], [levels], [group], cfg, camera)


def detect_groups(image, levels: Levels, cfg: DetectorConfig, camera: str) -> _Group:
    """Bright pixels -> simple blobs' peaks and finished merged observations (internal)."""
    group = _Group([], [])
    lin = _bright_points(image, levels, cfg, camera)
    if len(lin) == 0:
        return group
    w = image.shape[1]
    pts = np.stack([lin % w, lin // w], axis=1)
    g = image.reshape(-1)[lin].astype(np.float64)
    lab = _cluster_points(pts, image.shape, cfg.cluster_cell_px)
    peak_idx, umin, umax, vmin, vmax, roundness, order, starts = _group_stats(
        pts, g, lab, levels.background_dn, lin)
    if len(peak_idx) > cfg.max_blobs:
        raise FrameError(f"camera '{camera}': {len(peak_idx)} blobs (limit"
                         f" DetectorConfig.max_blobs = {cfg.max_blobs}): noise or a wrong"
                         " threshold; raise threshold_dn / threshold_sigma")
    peaks = pts[peak_idx].astype(np.int64)
    r1 = cfg.window_radius_px  # a simple blob lies within +-r of its peak
    simple = ((umin >= peaks[:, 0] - r1) & (umax <= peaks[:, 0] + r1)
              & (vmin >= peaks[:, 1] - r1) & (vmax <= peaks[:, 1] + r1)
              & (roundness >= cfg.merge_roundness))
    group.peaks.append(peaks[simple])
    ends = np.append(starts[1:], len(order))
    for i in np.flatnonzero(~simple):
        members = pts[order[starts[i] : ends[i]]].astype(np.int64)
        _careful(image, levels, cfg, (umin[i], vmin[i], umax[i], vmax[i]), members, group)
    return group


def _finish(images, levels_list, groups, cfg, camera, offsets=None) -> Detections:
    """Centroids of the simple blobs + the merged observations -> Detections."""
    index, peaks = [], []
    for i, grp in enumerate(groups):
        p = np.concatenate(grp.peaks) if grp.peaks else np.zeros((0, 2), np.int64)
        peaks.append(p)
        index.append(np.full(len(p), i))
    peaks = np.concatenate(peaks).astype(np.int64)
    index = np.concatenate(index).astype(np.int64)
    blobs = centroid_windows(images, index, peaks,
                             [lv.background_dn for lv in levels_list],
                             [lv.threshold_dn for lv in levels_list],
                             [lv.saturation_dn for lv in levels_list], cfg)
    uv = blobs.uv_px[blobs.ok]
    area, peak = blobs.area_px[blobs.ok], blobs.peak_dn[blobs.ok]
    roundness, flags = blobs.roundness[blobs.ok], blobs.flags[blobs.ok]
    if offsets is not None:
        uv = uv + np.asarray(offsets, dtype=np.float64)[index[blobs.ok]]
    extra_uv, extra = [], []
    for i, grp in enumerate(groups):
        for obs in grp.extra:
            off = np.zeros(2) if offsets is None else np.asarray(offsets[i], np.float64)
            extra_uv.append(np.asarray(obs[0], np.float64) + off)
            extra.append(obs[1:])
    if extra:
        uv = np.concatenate([uv, np.array(extra_uv)])
        e = np.array(extra, dtype=np.float64)
        area = np.concatenate([area, e[:, 0]])
        peak = np.concatenate([peak, e[:, 1]])
        roundness = np.concatenate([roundness, e[:, 2]])
        flags = np.concatenate([flags, e[:, 3].astype(np.uint8)])
    order = np.lexsort((uv[:, 0], uv[:, 1])) if len(uv) else np.zeros(0, np.int64)
    return Detections(camera, uv[order], area[order], peak[order], roundness[order], flags[order])


def object_frame_levels(frame: ObjectFrame, config: DetectorConfig | None = None) -> Levels:
    """Levels of an object-mode frame: background = frame.background_dn (or the
    config's), noise = RMS about it of the tile pixels within +-max(4 * 1.4826 * MAD, 3)
    DN (the unlit pixels of the tiles) [DN]."""
    cfg = config or DetectorConfig()
    sat = cfg.saturation_dn if cfg.saturation_dn is not None else _dtype_max(frame.tiles.dtype)
    bg = float(frame.background_dn) if cfg.background_dn is None else float(cfg.background_dn)
    dev = np.abs(frame.tiles.astype(np.float64).ravel() - bg)
    if dev.size:
        half = max(4.0 * 1.4826 * float(np.median(dev)), 3.0)
        core = dev[dev <= half]
        noise = float(np.sqrt(np.mean(core**2))) if core.size else 0.0
    else:
        noise = 0.0
    thr = (float(cfg.threshold_dn) if cfg.threshold_dn is not None
           else bg + max(cfg.threshold_sigma * noise, cfg.min_contrast_dn))
    return Levels(bg, noise, thr, sat)


def detect_object_frame(frame: ObjectFrame, config: DetectorConfig | None = None,
                        levels: Levels | None = None) -> Detections:
    """LED blobs of an object-mode frame (sparse tiles), same centroid code.

    Groups of touching tiles are pasted, each with a margin of background, into one
    small mosaic image, detected there, and mapped back to sensor pixels [px].
    Levels default to the frame's background_dn and the noise of the tile pixels.
    """
    cfg = config or DetectorConfig()
    t = frame.tile_px
    w, h = frame.size_px
    if len(frame.origins_px) == 0:
        return Detections.empty(frame.camera)
    if frame.tiles.dtype not in (np.uint8, np.uint16):
        raise FrameError(f"object frame '{frame.camera}': tiles must be uint8 or uint16, found"
                         f" {frame.tiles.dtype}")
    if levels is None:
        levels = object_frame_levels(frame, cfg)
    grid_w, grid_h = (w + t - 1) // t, (h + t - 1) // t
    cell = (frame.origins_px // t).astype(np.int64)
    # 8-connected groups of tiles, labelled 0 .. n_groups - 1
    _, tile_label = np.unique(_cluster_points(cell, (grid_h, grid_w), 1), return_inverse=True)
    n_groups = int(tile_label.max()) + 1
    gx0 = np.full(n_groups, grid_w)
    gy0 = np.full(n_groups, grid_h)
    gx1 = np.zeros(n_groups, np.int64)
    gy1 = np.zeros(n_groups, np.int64)
    np.minimum.at(gx0, tile_label, cell[:, 0])
    np.minimum.at(gy0, tile_label, cell[:, 1])
    np.maximum.at(gx1, tile_label, cell[:, 0])
    np.maximum.at(gy1, tile_label, cell[:, 1])
    margin = cfg.window_radius_px + 2
    # mosaic: groups stacked vertically, each with its own margin of background
    heights = (gy1 - gy0 + 1) * t + 2 * margin
    widths = (gx1 - gx0 + 1) * t + 2 * margin
    tops = np.concatenate([[0], np.cumsum(heights)[:-1]]).astype(np.int64)
    mosaic = np.full((max(int(heights.sum()), 8), max(int(widths.max()), 8)),
                     int(round(frame.background_dn)), dtype=frame.tiles.dtype)
    known = np.zeros(mosaic.shape, dtype=bool)
    mu = margin + frame.origins_px[:, 0].astype(np.int64) - gx0[tile_label] * t
    mv = tops[tile_label] + margin + frame.origins_px[:, 1].astype(np.int64) - gy0[tile_label] * t
    ar = np.arange(t)
    on_sensor = (((frame.origins_px[:, 1:2] + ar) < h)[:, :, None]
                 & ((frame.origins_px[:, 0:1] + ar) < w)[:, None, :])  # (n, t, t)
    rows = np.broadcast_to((mv[:, None] + ar)[:, :, None], on_sensor.shape)[on_sensor]
    cols = np.broadcast_to((mu[:, None] + ar)[:, None, :], on_sensor.shape)[on_sensor]
    mosaic[rows, cols] = frame.tiles[on_sensor]
    known[rows, cols] = True
    boxes = list(zip(gx0, gy0, strict=True))
    # the mosaic is mostly LED light: the over-exposure guard is for whole frames
    cfg_mosaic = replace(cfg, max_bright_fraction=1.0)
    group = detect_groups(check_image(mosaic, frame.camera), levels, cfg_mosaic, frame.camera)
    peaks = np.concatenate(group.peaks).astype(np.int64) if group.peaks else np.zeros((0, 2),
                                                                                      np.int64)
    zero = np.zeros(len(peaks), np.int64)
    lv = ([levels.background_dn], [levels.threshold_dn], [levels.saturation_dn])
    blobs = centroid_windows([mosaic], zero, peaks, *lv, cfg)
    # Unsent tiles hide the faint rim of a blob near a tile border, which pulls the
    # centroid inwards: fill those pixels with the fitted blob model and re-measure.
    image = mosaic
    for _ in range(cfg.object_impute_rounds if len(peaks) and not known.all() else 0):
        image = _impute(mosaic, known, blobs, levels.background_dn, cfg.window_radius_px + 3)
        blobs = centroid_windows([image], zero, peaks, *lv, cfg)
    uv = blobs.uv_px[blobs.ok]
    keep = blobs.ok
    area, peak, rnd, flags = (blobs.area_px[keep], blobs.peak_dn[keep], blobs.roundness[keep],
                              blobs.flags[keep])
    if group.extra:
        e = np.array([obs[1:] for obs in group.extra], dtype=np.float64)
        uv = np.concatenate([uv, np.array([obs[0] for obs in group.extra], np.float64)])
        area = np.concatenate([area, e[:, 0]])
        peak = np.concatenate([peak, e[:, 1]])
        rnd = np.concatenate([rnd, e[:, 2]])
        flags = np.concatenate([flags, e[:, 3].astype(np.uint8)])
    if len(uv) == 0:
        return Detections.empty(frame.camera)
    # map mosaic pixels back: which group (by row band), then the group's offset
    band = np.searchsorted(tops, np.floor(uv[:, 1]), side="right") - 1
    band = np.clip(band, 0, len(boxes) - 1)
    offset = np.stack([gx0 * t - margin, gy0 * t - margin - tops], axis=1).astype(np.float64)
    uv = uv + offset[band]
    edge = ((uv[:, 0] < 3 * cfg.window_sigma_px) | (uv[:, 1] < 3 * cfg.window_sigma_px)
            | (uv[:, 0] > w - 1 - 3 * cfg.window_sigma_px)
            | (uv[:, 1] > h - 1 - 3 * cfg.window_sigma_px))
    flags = np.where(edge, flags | FLAG_EDGE, flags & ~np.uint8(FLAG_EDGE)).astype(np.uint8)
    order = np.lexsort((uv[:, 0], uv[:, 1]))
    return Detections(frame.camera, uv[order], area[order], peak[order], rnd[order],
                      flags[order])


def _impute(mosaic, known, blobs: Blobs, background_dn: float, radius_px: int) -> np.ndarray:
    """float64 copy of `mosaic` with its unknown pixels near each blob set to
    background + the sum of the blobs' Gaussian models (sigma_px, amplitude_dn)."""
    ok = blobs.ok
    uv, s, a = blobs.uv_px[ok], blobs.sigma_px[ok], blobs.amplitude_dn[ok]
    h, w = mosaic.shape
    centres = np.rint(uv).astype(np.int64)
    offs = np.arange(-radius_px, radius_px + 1)
    cols = np.clip(centres[:, 0:1] + offs, 0, w - 1)  # (n, k)
    rows = np.clip(centres[:, 1:2] + offs, 0, h - 1)
    gu = np.exp(-0.5 * ((cols - uv[:, 0:1]) / s[:, None]) ** 2)
    gv = np.exp(-0.5 * ((rows - uv[:, 1:2]) / s[:, None]) ** 2)
    values = a[:, None, None] * gv[:, :, None] * gu[:, None, :]
    flat = rows[:, :, None] * w + cols[:, None, :]
    model = np.bincount(flat.ravel(), weights=values.ravel(), minlength=h * w).reshape(h, w)
    return np.where(known, mosaic.astype(np.float64), background_dn + model)
