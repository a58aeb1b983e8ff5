"""Detection settings and the grey levels of one frame: the first stage of detection.

Takes a grey frame, (h, w) uint8 or uint16 indexed `image[v, u]` with pixels OpenCV
(u, v) = (column, row), and gives its `Levels` [DN]: background (median of a strided
sample), noise (std of the sample within +-max(4 * 1.4826 * MAD, 3) DN of it) and the
threshold `background + max(threshold_sigma * noise, min_contrast_dn)` (or
`DetectorConfig.threshold_dn`); a pixel is bright when its value is > the threshold.
`check_image` validates a frame for every later stage; `DetectorConfig` holds the
settings of all detection stages. Grey levels are DN (digital numbers) of the sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from irtrack.records.errors import ConfigError, FrameError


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


def dtype_max(dtype) -> float:
    """Largest grey level of an integer dtype [DN] (the default saturation level)."""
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
    saturation = cfg.saturation_dn if cfg.saturation_dn is not None else dtype_max(image.dtype)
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

