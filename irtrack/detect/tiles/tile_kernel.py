"""The compiled kernel of the tracking windows read straight from object-mode tiles.

Takes the tiles of every camera of one frame set (irtrack.detect.tiles.tile_pixels.TileImages),
per-camera grey levels [DN] (`CameraLevels`), (n_cams, n_markers, 2) predicted pixels
(u, v) [px] (NaN = none) and the settings (`KernelSettings`); gives, per camera and
marker, a status (irtrack.detect.windows: FOUND, NO_PREDICTION, LOST, AMBIGUOUS), the
peak pixel and a result row with the columns irtrack.detect.tiles.tile_centroid.COL_*
(`WindowResults`), in one compiled call for all cameras and markers:

1. the brightest pixel of the 2 x 2-opened bright mask in the search window;
2. a check window around it must show the whole blob and the same peak;
3. the centroid of irtrack.detect.tiles.tile_centroid.blob_centroid, with the imputation of
   irtrack.detect.object_frame.detect_object_frame: pixels of unsent tiles read as the
   background in the first pass, then `impute_rounds` times as background + the
   Gaussian models (sigma, amplitude) of the camera's blobs, and the blob re-measured;
   a blob whose windows read only sent pixels skips those passes, which could not
   change it, and one started from its model of the last set is measured once
   (irtrack.detect.tiles.tile_measure);
4. statuses: AMBIGUOUS when elongated, LOST without a valid centroid, else FOUND.

Steps 1, 2 and 4 are those of irtrack.detect.windows.detect_windows on whole frames,
step 3 gives detect_object_frame's centroids; the tests compare both. The windows and
blobs can be split over threads (numba prange): each is computed alone from what the pass
before left, so the results do not depend on the split.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from irtrack.detect.levels import DetectorConfig, Levels
from irtrack.detect.object_frame import IMPUTE_EXTRA_PX
from irtrack.detect.tiles.tile_centroid import (
    COL_AMPLITUDE,
    COL_AREA,
    COL_EDGE,
    COL_FIRST_U,
    COL_FIRST_V,
    COL_OK,
    COL_PEAK,
    COL_ROUNDNESS,
    COL_SATURATED,
    COL_SIGMA,
    COL_U,
    COL_V,
)
from irtrack.detect.tiles.tile_measure import chunk_bounds, measure_blobs, measure_blobs_parallel
from irtrack.detect.tiles.tile_pixels import (
    bright_rows,
    brightest_opened,
    camera_pixels,
    fill_window,
    is_opened,
    new_models,
    opened_rows,
    read_known,
)
from irtrack.detect.windows import AMBIGUOUS, FOUND, LOST, NO_PREDICTION


class CameraLevels(NamedTuple):
    """Grey levels per camera [DN], (n_cams,) float64 each: fill_dn, what the pixels of
    unsent tiles read before any blob is modelled (the frame's background, rounded);
    the background, threshold (bright: value > threshold) and saturation levels."""

    fill_dn: np.ndarray
    background_dn: np.ndarray
    threshold_dn: np.ndarray
    saturation_dn: np.ndarray


class KernelSettings(NamedTuple):
    """DetectorConfig's settings as the kernel uses them.

    search_radius_px s: the peak is searched within +-s of the prediction [px];
    window_radius_px r; window_sigma_px: sigma of the first centroid step's weight [px];
    n_iterations: Newton steps after the first; merge_roundness: rounder than this or
    AMBIGUOUS; impute_rounds: passes with the unsent pixels modelled; edge_px: COL_EDGE
    margin [px]; warm_rounds: passes after the first of a blob started from a prior model.
    """

    search_radius_px: int
    window_radius_px: int
    window_sigma_px: float
    n_iterations: int
    merge_roundness: float
    impute_rounds: int
    edge_px: float
    warm_rounds: int


class WindowResults(NamedTuple):
    """Outputs per camera and marker: columns (n_cams, n_markers, N_COLUMNS) float64
    (COL_*); status (n_cams, n_markers) int8; peak_px (n_cams, n_markers, 2) float64
    integer peak pixel (u, v), NaN unless FOUND; first (n_cams, n_markers) bool, FOUND
    and the first window of its peak pixel in the camera."""

    columns: np.ndarray
    status: np.ndarray
    peak_px: np.ndarray
    first: np.ndarray


class PatchScratch(NamedTuple):
    """Per window (n_cams * n_markers, P, P), P = 2 (r + 2) + 1, reused between calls:
    known float64, the sent pixels around the blob's peak (NaN where not sent);
    unsent bool, True where not sent."""

    known: np.ndarray
    unsent: np.ndarray


def camera_levels(ts, levels) -> CameraLevels:
    """CameraLevels of a tile set (irtrack.detect.tiles.tile_set.TileSet) and its cameras' Levels
    (None: background 0, nothing bright)."""
    lv = [lv or Levels(0.0, 0.0, np.inf, np.inf) for lv in levels]
    return CameraLevels(ts.fill_dn.copy(), np.array([x.background_dn for x in lv], np.float64),
                        np.array([x.threshold_dn for x in lv], np.float64),
                        np.array([x.saturation_dn for x in lv], np.float64))


def kernel_settings(cfg: DetectorConfig, search_radius_px: int = 4,
                    warm_rounds: int = 0) -> KernelSettings:
    """DetectorConfig -> the kernels' KernelSettings."""
    return KernelSettings(int(search_radius_px), cfg.window_radius_px, float(cfg.window_sigma_px),
                          cfg.n_iterations, float(cfg.merge_roundness), cfg.object_impute_rounds,
                          3.0 * cfg.window_sigma_px, int(warm_rounds))


# ---------------------------------------------------------------- all windows of a set


@njit(cache=True, error_model="numpy")
def search_peak(values, rows, pixels, cu, cv, fill_dn, threshold_dn):
    """Brightest pixel of the 2 x 2-opened bright mask in the search window centred at
    (cu, cv) of a camera (CameraPixels; values (m, m) and rows (2, m) int64 scratch, unsent
    pixels at fill_dn), first in raster order on ties -> (found, u, v) [px]."""
    m = values.shape[0]
    s = m // 2
    fill_window(values, pixels, cu, cv, fill_dn)
    bright_rows(values, threshold_dn, rows)
    best, bi, bj = brightest_opened(values, rows)
    return best >= 0, cu + bj - s, cv + bi - s


@njit(cache=True, error_model="numpy")
def check_blob(known, unsent, rows, pixels, qu, qv, fill_dn, threshold_dn):
    """Read the blob's patch around its peak (qu, qv) (known / unsent (P, P) <- the sent
    pixels, NaN where not sent, which is never bright; rows (2, P) int64 scratch) and check
    it: True when the whole blob lies within +-(P // 2 - 2) of the peak (no opened pixel on
    the ring one further) and the peak is its brightest opened pixel."""
    read_known(known, unsent, pixels, qu, qv)
    p = known.shape[0]
    fill_bright = fill_dn > threshold_dn
    for i in range(p):
        bits = 0
        for j in range(p):
            if (known[i, j] > threshold_dn) or (fill_bright and unsent[i, j]):
                bits |= 1 << j
        rows[0, i] = bits
    opened_rows(rows, p)  # exact within +-(P // 2 - 1)
    ring = (1 << 1) | (1 << (p - 2))  # columns 1 and p - 2
    inner = ((1 << (p - 2)) - 1) & ~3  # columns 2 .. p - 3
    if (rows[1, 1] | rows[1, p - 2]) & (inner | ring):
        return False  # the blob reaches the ring: it extends beyond the window
    best = -1.0
    bi = 0
    bj = 0
    for i in range(2, p - 2):
        bits = rows[1, i]
        if bits & ring:
            return False
        bits &= inner
        for j in range(2, p - 2):
            if bits >> j & 1 and (fill_dn if unsent[i, j] else known[i, j]) > best:
                best = fill_dn if unsent[i, j] else known[i, j]
                bi = i
                bj = j
    return bi == p // 2 and bj == p // 2


@njit(cache=True, error_model="numpy")
def find_range(images, levels, pred, settings, results, patches, good, peaks, lo, hi):
    """Steps 1-2 for the windows g = lo .. hi - 1 (g = c * n_markers + m): status
    NO_PREDICTION (none, or off the sensor), LOST (no opened bright pixel in the search
    window), AMBIGUOUS (the blob reaches beyond the window or its peak is elsewhere); else
    good[g] = True and peaks[g] = the peak pixel (u, v)."""
    n_markers = pred.shape[1]
    status = results.status
    ks = 2 * settings.search_radius_px + 1
    search = np.empty((ks, ks))
    p = patches.known.shape[1]
    rows = np.empty((2, max(ks, p)), np.int64)
    for g in range(lo, hi):
        c = g // n_markers
        m = g - c * n_markers
        w, h = images.sizes_px[c, 0], images.sizes_px[c, 1]
        status[c, m] = NO_PREDICTION
        pu, pv = pred[c, m, 0], pred[c, m, 1]
        if not (pu > -0.5 and pv > -0.5 and pu < w - 0.5 and pv < h - 0.5):
            continue
        status[c, m] = LOST
        pixels = camera_pixels(images, c)
        fill, threshold = levels.fill_dn[c], levels.threshold_dn[c]
        found, qu, qv = search_peak(search, rows, pixels, int(np.rint(pu)), int(np.rint(pv)),
                                    fill, threshold)
        if not found:
            continue
        if not check_blob(patches.known[g], patches.unsent[g], rows, pixels, qu, qv, fill,
                          threshold):
            status[c, m] = AMBIGUOUS
            continue
        good[g] = True
        peaks[g, 0] = qu
        peaks[g, 1] = qv


@njit(cache=True, error_model="numpy")
def find_blobs(images, levels, pred, settings, results, patches, good, peaks):
    """Steps 1-2 for every camera and marker (find_range over all windows)."""
    find_range(images, levels, pred, settings, results, patches, good, peaks, 0, good.shape[0])


@njit(cache=True, error_model="numpy", parallel=True)
def find_blobs_parallel(images, levels, pred, settings, results, patches, good, peaks,
                        n_chunks):
    """find_blobs with the windows split into n_chunks chunks run in parallel (each window
    writes only its own outputs: the same results as find_blobs)."""
    for ch in prange(n_chunks):
        lo, hi = chunk_bounds(good.shape[0], n_chunks, ch)
        find_range(images, levels, pred, settings, results, patches, good, peaks, lo, hi)


@njit(cache=True, error_model="numpy")
def finish_statuses(images, settings, results, good, peaks):
    """Step 4: a good blob is AMBIGUOUS when elongated (roundness < merge_roundness: maybe
    merged, the full search decides), LOST without a valid centroid, else FOUND, with
    its peak pixel, COL_EDGE and `first`."""
    n_cams, n_markers = results.status.shape[0], results.status.shape[1]
    e = settings.edge_px
    status = results.status
    columns = results.columns
    for c in range(n_cams):
        w, h = images.sizes_px[c, 0], images.sizes_px[c, 1]
        lo = c * n_markers
        for g in range(lo, lo + n_markers):
            if not good[g]:
                continue
            m = g - lo
            if columns[c, m, COL_ROUNDNESS] < settings.merge_roundness:
                status[c, m] = AMBIGUOUS
                continue
            if columns[c, m, COL_OK] <= 0:
                continue  # LOST
            status[c, m] = FOUND
            results.peak_px[c, m, 0] = peaks[g, 0]
            results.peak_px[c, m, 1] = peaks[g, 1]
            u, v = columns[c, m, COL_U], columns[c, m, COL_V]
            columns[c, m, COL_EDGE] = 1.0 if u < e or v < e or u > w - 1 - e or v > h - 1 - e \
                else 0.0
            results.first[c, m] = True
            for g2 in range(lo, g):
                if status[c, g2 - lo] == FOUND and peaks[g2, 0] == peaks[g, 0] \
                        and peaks[g2, 1] == peaks[g, 1]:
                    results.first[c, m] = False
                    break


@njit(cache=True, error_model="numpy")
def fill_lut(images, tile_cam, origins_px, value_of_tile):
    """lut[camera, row, column] of every tile <- its index (value_of_tile) or -1."""
    t = images.tile_px
    for b in range(images.tiles.shape[0]):
        images.lut[tile_cam[b], origins_px[b, 1] // t, origins_px[b, 0] // t] = \
            b if value_of_tile else -1


@njit(cache=True, error_model="numpy")
def tile_windows_kernel(images, tile_cam, origins_px, levels, pred, settings, results,
                        patches, priors):
    """All cameras and markers of one frame set: peak search, checks, centroid passes,
    statuses (irtrack.detect.windows.detect_windows's, on tiles; the centroids of
    irtrack.detect.object_frame.detect_object_frame, imputation included).

    images TileImages, its lut all -1: filled here from tile_cam (n_tiles,) int64 (the
    camera of each tile) and origins_px (n_tiles, 2) int64 (u0, v0), restored on return;
    levels CameraLevels; pred (n_cams, n_markers, 2) predicted (u, v) [px], NaN = none;
    settings KernelSettings; results WindowResults (written); patches PatchScratch;
    priors (n_cams * n_markers, N_PRIOR_COLUMNS) prior blob models (NaN = none:
    start_models).
    """
    fill_lut(images, tile_cam, origins_px, True)
    n = pred.shape[0] * pred.shape[1]
    good = np.zeros(n, np.bool_)
    peaks = np.zeros((n, 2), np.int64)
    models = new_models(n, settings.window_radius_px + IMPUTE_EXTRA_PX)
    find_blobs(images, levels, pred, settings, results, patches, good, peaks)
    measure_blobs(images, levels, settings, results, patches, good, peaks, models, priors)
    finish_statuses(images, settings, results, good, peaks)
    fill_lut(images, tile_cam, origins_px, False)


@njit(cache=True, error_model="numpy")
def tile_windows_kernel_parallel(images, tile_cam, origins_px, levels, pred, settings,
                                 results, patches, priors, n_threads):
    """tile_windows_kernel with the windows and blobs split over n_threads threads (the
    same results: every window and blob is computed alone); compiled only when used."""
    fill_lut(images, tile_cam, origins_px, True)
    n = pred.shape[0] * pred.shape[1]
    good = np.zeros(n, np.bool_)
    peaks = np.zeros((n, 2), np.int64)
    models = new_models(n, settings.window_radius_px + IMPUTE_EXTRA_PX)
    find_blobs_parallel(images, levels, pred, settings, results, patches, good, peaks,
                        n_threads)
    measure_blobs_parallel(images, levels, settings, results, patches, good, peaks, models,
                           priors, n_threads)
    finish_statuses(images, settings, results, good, peaks)
    fill_lut(images, tile_cam, origins_px, False)


@njit(cache=True, error_model="numpy")
def unexplained_light(images, tile_cam, origins_px, bounds, c, threshold_dn, peaks_px, box_px):
    """How many opened bright pixels (tile_pixels.is_opened) camera c's tiles (bounds[c] ..
    bounds[c + 1] - 1) hold beyond +-box_px of every peak of peaks_px (k, 2) int64 [px]:
    light that the windows of those peaks do not explain (a window's check saw its whole
    blob within +-(P // 2 - 2) of its peak). images' lut all -1: filled with camera c's
    tiles here and reset on return."""
    t = images.tile_px
    lo, hi = bounds[c], bounds[c + 1]
    for b in range(lo, hi):
        images.lut[c, origins_px[b, 1] // t, origins_px[b, 0] // t] = b
    pixels = camera_pixels(images, c)
    tiles = images.tiles
    w, h = images.sizes_px[c, 0], images.sizes_px[c, 1]
    n = 0
    for b in range(lo, hi):
        u0, v0 = origins_px[b, 0], origins_px[b, 1]
        for i in range(t):
            v = v0 + i
            for j in range(t):
                u = u0 + j
                if u >= w or v >= h or not tiles[b, i, j] > threshold_dn:
                    continue
                explained = False
                for q in range(peaks_px.shape[0]):
                    if abs(u - peaks_px[q, 0]) <= box_px and abs(v - peaks_px[q, 1]) <= box_px:
                        explained = True
                        break
                if not explained and is_opened(pixels, threshold_dn, u, v):
                    n += 1
    for b in range(lo, hi):
        images.lut[c, origins_px[b, 1] // t, origins_px[b, 0] // t] = -1
    return n


@njit(cache=True, error_model="numpy")
def window_outputs(columns, status, uv, area, peak, roundness, flags, models, saturated_flag,
                   edge_flag):
    """The per-window outputs of WindowDetections from the result columns (n_cams,
    n_markers, N_COLUMNS): uv (.., 2), area, peak, roundness, models (.., 6: COL_U, COL_V,
    COL_SIGMA, COL_AMPLITUDE, COL_FIRST_U, COL_FIRST_V), NaN unless FOUND; flags uint8
    saturated_flag / edge_flag bits of COL_SATURATED / COL_EDGE, 0 unless FOUND."""
    for c in range(status.shape[0]):
        for m in range(status.shape[1]):
            col = columns[c, m]
            if status[c, m] == FOUND:
                uv[c, m, 0], uv[c, m, 1] = col[COL_U], col[COL_V]
                area[c, m], peak[c, m], roundness[c, m] = col[COL_AREA], col[COL_PEAK], \
                    col[COL_ROUNDNESS]
                f = saturated_flag if col[COL_SATURATED] > 0 else 0
                flags[c, m] = f | (edge_flag if col[COL_EDGE] > 0 else 0)
                models[c, m, 0], models[c, m, 1] = col[COL_U], col[COL_V]
                models[c, m, 2], models[c, m, 3] = col[COL_SIGMA], col[COL_AMPLITUDE]
                models[c, m, 4], models[c, m, 5] = col[COL_FIRST_U], col[COL_FIRST_V]
            else:
                uv[c, m, 0], uv[c, m, 1] = np.nan, np.nan
                area[c, m], peak[c, m], roundness[c, m] = np.nan, np.nan, np.nan
                flags[c, m] = 0
                for q in range(6):
                    models[c, m, q] = np.nan
