"""Residual analysis per camera: the centroid noise floor, structure, coverage.

Noise floor. A calibration's residual field is the centroid noise plus whatever
the model misses (a principal point held at the wrong place, a missing k2), and
the second part is smooth across the image. The difference of the residuals of
two sightings close together in the image cancels the smooth part and keeps the
noise: with r the residual and h the per-axis leverage (calibration.covariance),

    sigma^2 = median(|r_i - r_j|^2 / ((1 - h_i) + (1 - h_j))) / (2 ln 2)

per axis, j the nearest sighting of another frame (|d|^2 / var is chi^2 with 2
degrees of freedom, median 2 ln 2). When the detector's own figure is
known (`noise_px`), it replaces this estimate. Nearest neighbours are chosen by
position, so repeated sightings of one point (whose distance is their noise) would
bias the estimate low: for those the scatter about each point's mean sighting is
used instead, sum |r - mean|^2 / (2 sum (n_g - 1)).

Structure. The residuals binned by image position (a 4 x 4 grid) and by radius
from the principal point (rings of equal counts, radial component), each bin's
mean tested against zero with the noise floor: chi^2 = sum n_k |mean_k|^2 /
(sigma^2 (1 - h_k)), p-value from scipy.stats.chi2; the amplitude is the RMS of
the systematic part, sqrt(max(0, sum n_k |mean_k|^2 - dof sigma^2) / n) [px].

Coverage: the fraction of a camera's sightings in each image quadrant and the
largest radius reached, relative to the half diagonal.

Pixels are distorted (u, v) [px]; residual_px = projected - observed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import chi2

GRID = 4  # cells per image side for the position test
RINGS = 6  # radial bins (equal counts)
MIN_PER_BIN = 8
NEIGHBOURS = 4  # nearest sightings searched for one of another frame
QUADRANTS = ("top-left", "top-right", "bottom-left", "bottom-right")


@dataclass(frozen=True)
class StructureTest:
    """chi^2 test of binned residual means: statistic, degrees of freedom, p-value,
    amplitude of the systematic part [px] (2-D RMS for position, radial for rings)."""

    chi2: float
    dof: int
    p_value: float
    amplitude_px: float


@dataclass(frozen=True)
class CameraResiduals:
    """One camera's residuals against its noise floor (all figures 2-D RMS [px]).

    rms_px: RMS of the inlier residuals; expected_rms_px: what the noise floor
    alone would leave, noise_px x sqrt(mean(1 - h)); noise_px: the noise floor
    (neighbouring residuals or given); fit_noise_px: the noise the residuals imply
    if the model were right, rms / sqrt(mean(1 - h)).
    """

    n: int
    rms_px: float
    expected_rms_px: float
    noise_px: float
    fit_noise_px: float
    mean_leverage: float
    position: StructureTest
    radial: StructureTest
    quadrants: tuple[float, float, float, float]
    max_radius: float

    @property
    def excess(self) -> float:
        """rms / expected rms: 1 at the noise floor."""
        return self.rms_px / self.expected_rms_px if self.expected_rms_px > 0 else np.inf


def neighbour_sigma(uv_px: np.ndarray, residual_px: np.ndarray, leverage: np.ndarray,
                    frame: np.ndarray, max_distance_px: float) -> float:
    """Per-axis centroid noise [px] from residual differences of nearest sightings of
    other frames within max_distance_px (NaN with fewer than 20 such pairs)."""
    n = len(uv_px)
    if n < 21:
        return float("nan")
    k = min(NEIGHBOURS + 1, n)
    dist, idx = cKDTree(uv_px).query(uv_px, k=k)
    other = frame[idx] != frame[:, None]
    other[:, 0] = False  # itself
    first = np.argmax(other, axis=1)
    has = other[np.arange(n), first]
    j = idx[np.arange(n), first]
    close = has & (dist[np.arange(n), first] <= max_distance_px)
    if close.sum() < 20:
        return float("nan")
    i, j = np.flatnonzero(close), j[close]
    d = residual_px[i] - residual_px[j]
    var = (1.0 - leverage[i]) + (1.0 - leverage[j])
    z = np.einsum("ni,ni->n", d, d) / np.maximum(var, 1e-6)
    return float(np.sqrt(np.median(z) / (2.0 * np.log(2.0))))


def repeat_sigma(residual_px: np.ndarray, group: np.ndarray) -> float:
    """Per-axis centroid noise [px] from repeated sightings of one point (a static target):
    the scatter about each group's mean, sum |r - mean|^2 / (2 sum (n_g - 1)); NaN with
    fewer than 20 repeats."""
    _, inverse, counts = np.unique(group, return_inverse=True, return_counts=True)
    dof = float(np.sum(counts - 1))
    if dof < 20:
        return float("nan")
    sums = np.zeros((len(counts), 2))
    np.add.at(sums, inverse, residual_px)
    d = residual_px - sums[inverse] / counts[inverse, None]
    return float(np.sqrt(np.sum(d * d) / (2.0 * dof)))


def _binned_test(labels: np.ndarray, values: np.ndarray, scale: np.ndarray,
                 sigma: float) -> StructureTest:
    """chi^2 of the bin means of `values` (n, d) against 0, noise sigma^2 scale per value."""
    stat, dof, excess, n_used = 0.0, 0, 0.0, 0
    d = values.shape[1]
    for k in np.unique(labels):
        mine = labels == k
        n_k = int(mine.sum())
        if n_k < MIN_PER_BIN:
            continue
        mean = values[mine].mean(0)
        var = sigma ** 2 * float(scale[mine].mean()) / n_k
        stat += float(mean @ mean) / var
        excess += n_k * (float(mean @ mean) - d * var)
        dof += d
        n_used += n_k
    if dof == 0 or not np.isfinite(sigma) or sigma <= 0:
        return StructureTest(float("nan"), dof, float("nan"), float("nan"))
    return StructureTest(stat, dof, float(chi2.sf(stat, dof)),
                         float(np.sqrt(max(excess, 0.0) / n_used)))


def analyse_camera(uv_px: np.ndarray, residual_px: np.ndarray, leverage: np.ndarray,
                   frame: np.ndarray, size_px: tuple[int, int], principal_point_px,
                   noise_px: float | None = None,
                   group: np.ndarray | None = None) -> CameraResiduals:
    """Residual analysis of one camera's inlier sightings.

    Args:
        uv_px: (n, 2) observed pixels; residual_px: (n, 2) projected - observed [px].
        leverage: (n,) per-axis leverage; frame: (n,) frame (or target point) index.
        size_px: (width, height); principal_point_px: (2,) the fitted principal point.
        noise_px: the known centroid noise (2-D RMS) [px], None = estimate it.
        group: (n,) the point each sighting is of, when points are seen repeatedly (a
            static target): the noise is then their scatter (repeat_sigma).
    """
    w, h = size_px
    n = len(uv_px)
    half_diag = 0.5 * float(np.hypot(w, h))
    one_minus_h = 1.0 - leverage
    rms = float(np.sqrt(np.mean(np.einsum("ni,ni->n", residual_px, residual_px)))) if n else \
        float("nan")
    mean_keep = float(one_minus_h.mean()) if n else 1.0
    if noise_px is None:
        sigma = float("nan") if group is None else repeat_sigma(residual_px, group)
        if not np.isfinite(sigma):
            sigma = neighbour_sigma(uv_px, residual_px, leverage, frame, 0.1 * half_diag)
    else:
        sigma = float(noise_px) / np.sqrt(2.0)
    fit_sigma = rms / np.sqrt(2.0 * mean_keep) if n else float("nan")
    if not np.isfinite(sigma):
        sigma = fit_sigma  # too few close pairs: the residuals are all there is
    cell = (np.clip((uv_px[:, 0] / w * GRID).astype(int), 0, GRID - 1) * GRID
            + np.clip((uv_px[:, 1] / h * GRID).astype(int), 0, GRID - 1))
    position = _binned_test(cell, residual_px, one_minus_h, sigma)
    offset = uv_px - np.asarray(principal_point_px, dtype=np.float64)
    radius = np.linalg.norm(offset, axis=1)
    unit = offset / np.maximum(radius, 1e-9)[:, None]
    radial_component = np.einsum("ni,ni->n", residual_px, unit)[:, None]
    edges = np.quantile(radius, np.linspace(0, 1, RINGS + 1)[1:-1]) if n else np.zeros(0)
    radial = _binned_test(np.searchsorted(edges, radius), radial_component, one_minus_h,
                          sigma)
    left, top = uv_px[:, 0] < w / 2, uv_px[:, 1] < h / 2
    quadrants = tuple(float(np.mean(m)) if n else 0.0 for m in
                      (left & top, ~left & top, left & ~top, ~left & ~top))
    return CameraResiduals(
        n=n, rms_px=rms, expected_rms_px=float(np.sqrt(2.0 * mean_keep)) * sigma,
        noise_px=float(np.sqrt(2.0)) * sigma, fit_noise_px=float(np.sqrt(2.0)) * fit_sigma,
        mean_leverage=1.0 - mean_keep, position=position, radial=radial,
        quadrants=quadrants,
        max_radius=float(radius.max() / half_diag) if n else 0.0)


def camera_sigmas(analyses: list[CameraResiduals]) -> tuple[np.ndarray, float]:
    """Per-camera noise per axis (n_cams,) and the pooled reference sigma_ref [px]."""
    sig = np.array([a.noise_px / np.sqrt(2.0) for a in analyses])
    n = np.array([a.n for a in analyses], dtype=np.float64)
    ok = np.isfinite(sig) & (sig > 0) & (n > 0)
    if not ok.any():
        return np.ones(len(analyses)), 1.0
    ref = float(np.sqrt(np.sum(n[ok] * sig[ok] ** 2) / n[ok].sum()))
    return np.where(ok, sig, ref), ref


def variance_factor(analyses: list[CameraResiduals]) -> float:
    """The a posteriori variance factor: the inlier residuals' mean square over what the noise
    floors alone would leave (each camera's excess^2), pooled over the sightings; 1 when the
    residuals are at the noise floor (NaN-free: 1 without residuals)."""
    n = np.array([a.n for a in analyses], dtype=np.float64)
    e = np.array([a.excess for a in analyses])
    ok = np.isfinite(e) & (n > 0)
    return float(np.sum(n[ok] * e[ok] ** 2) / n[ok].sum()) if ok.any() else 1.0
