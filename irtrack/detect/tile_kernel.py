"""The compiled kernel of the tracking windows read straight from object-mode tiles.

Takes the tiles of every camera of one frame set (irtrack.detect.tile_pixels.TileImages),
per-camera grey levels [DN] (`CameraLevels`), (n_cams, n_markers, 2) predicted pixels
(u, v) [px] (NaN = none) and the settings (`KernelSettings`); gives, per camera and
marker, a status (irtrack.detect.windows: FOUND, NO_PREDICTION, LOST, AMBIGUOUS), the
peak pixel and a result row with the columns irtrack.detect.tile_centroid.COL_*
(`WindowResults`), in one compiled call for all cameras and markers:

1. the brightest pixel of the 2 x 2-opened bright mask in the search window;
2. a check window around it must show the whole blob and the same peak;
3. the centroid of irtrack.detect.tile_centroid.blob_centroid, with the imputation of
   irtrack.detect.object_frame.detect_object_frame: pixels of unsent tiles read as the
   background in the first pass, then `impute_rounds` times as background + the
   Gaussian models (sigma, amplitude) of the camera's blobs, and the blob re-measured;
   a blob whose windows read only sent pixels skips those passes, which could not
   change it;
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
from irtrack.detect.tile_centroid import (
    COL_AMPLITUDE,
    COL_EDGE,
    COL_FIRST_U,
    COL_FIRST_V,
    COL_IN_PATCH,
    COL_OK,
    COL_ROUNDNESS,
    COL_SIGMA,
    COL_U,
    COL_V,
    N_COLUMNS,
    blob_centroid,
)
from irtrack.detect.tile_pixels import (
    MODEL_AMPLITUDE,
    MODEL_SIGMA,
    MODEL_U,
    MODEL_V,
    CameraPass,
    camera_pixels,
    fill_window,
    model_profiles,
    model_tables,
    new_models,
    opened,
    patch_pass,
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
    """CameraLevels of a tile set (irtrack.detect.tile_set.TileSet) and its cameras' Levels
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
def search_peak(values, bright, mask, pixels, cu, cv, fill_dn, threshold_dn):
    """Brightest pixel of the 2 x 2-opened bright mask in the search window centred at
    (cu, cv) of a camera (CameraPixels; values, bright, mask (m, m) scratch, unsent pixels
    at fill_dn), first in raster order on ties -> (found, u, v) [px]."""
    m = values.shape[0]
    s = m // 2
    fill_window(values, pixels, cu, cv, fill_dn)
    for i in range(m):
        for j in range(m):
            bright[i, j] = values[i, j] > threshold_dn
    opened(bright, mask)
    best = -1.0
    bi = 0
    bj = 0
    for i in range(m):
        for j in range(m):
            if mask[i, j] and values[i, j] > best:
                best = values[i, j]
                bi = i
                bj = j
    return best >= 0, cu + bj - s, cv + bi - s


@njit(cache=True, error_model="numpy")
def check_blob(known, unsent, bright, mask, pixels, qu, qv, fill_dn, threshold_dn):
    """Read the blob's patch around its peak (qu, qv) (known / unsent (P, P) <- the sent
    pixels, NaN where not sent, which is never bright; bright, mask (P, P) scratch) and
    check it: True when the whole blob lies within +-(P // 2 - 2) of the peak (no opened
    pixel on the ring one further) and the peak is its brightest opened pixel."""
    read_known(known, unsent, pixels, qu, qv)
    p = known.shape[0]
    fill_bright = fill_dn > threshold_dn
    for i in range(p):
        for j in range(p):
            bright[i, j] = (known[i, j] > threshold_dn) or (fill_bright and unsent[i, j])
    opened(bright, mask)  # exact within +-(P // 2 - 1)
    extends = False
    best = -1.0
    bi = 0
    bj = 0
    for i in range(1, p - 1):
        for j in range(1, p - 1):
            if not mask[i, j]:
                continue
            if i == 1 or j == 1 or i == p - 2 or j == p - 2:
                extends = True
            elif (fill_dn if unsent[i, j] else known[i, j]) > best:
                best = fill_dn if unsent[i, j] else known[i, j]
                bi = i
                bj = j
    return not (extends or bi != p // 2 or bj != p // 2)


@njit(cache=True, error_model="numpy")
def chunk_bounds(n, n_chunks, ch):
    """Items lo .. hi - 1 of chunk ch when n items are split into n_chunks contiguous
    chunks of sizes differing by at most one."""
    return (ch * n) // n_chunks, ((ch + 1) * n) // n_chunks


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
    search_bright = np.empty((ks, ks), np.bool_)
    search_mask = np.empty((ks, ks), np.bool_)
    p = patches.known.shape[1]
    check_bright = np.empty((p, p), np.bool_)
    check_mask = np.empty((p, p), np.bool_)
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
        found, qu, qv = search_peak(search, search_bright, search_mask, pixels,
                                    int(np.rint(pu)), int(np.rint(pv)), fill, threshold)
        if not found:
            continue
        if not check_blob(patches.known[g], patches.unsent[g], check_bright, check_mask,
                          pixels, qu, qv, fill, threshold):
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
def near_models(near, params, on, peaks, g, lo, hi, reach):
    """near[:n] <- the models (params (n_blobs, 4), on) of blobs lo .. hi - 1 whose rounded
    centroid lies within +-reach of blob g's peak [px] (those that can reach its
    windows) -> n."""
    n = 0
    pu, pv = peaks[g, 0], peaks[g, 1]
    for g2 in range(lo, hi):
        if on[g2] and abs(np.rint(params[g2, MODEL_U]) - pu) <= reach \
                and abs(np.rint(params[g2, MODEL_V]) - pv) <= reach:
            near[n] = g2
            n += 1
    return n


@njit(cache=True, error_model="numpy")
def update_models(models, on, columns, good, peaks, n_markers):
    """models <- the blobs of this pass (columns (n_cams, n_markers, N_COLUMNS)); on (n,)
    bool <- a good blob with a valid centroid, once per peak pixel and camera; the tables
    of the models that are on."""
    params = models.params
    for c in range(columns.shape[0]):
        lo = c * n_markers
        for g in range(lo, lo + n_markers):
            m = g - lo
            first = good[g] and columns[c, m, COL_OK] > 0
            if first:
                for g2 in range(lo, g):
                    if good[g2] and peaks[g2, 0] == peaks[g, 0] and peaks[g2, 1] == peaks[g, 1]:
                        first = False
                        break
            on[g] = first
            params[g, MODEL_U] = columns[c, m, COL_U]
            params[g, MODEL_V] = columns[c, m, COL_V]
            params[g, MODEL_SIGMA] = columns[c, m, COL_SIGMA]
            params[g, MODEL_AMPLITUDE] = columns[c, m, COL_AMPLITUDE]
    model_tables(models, on)


# columns of the priors of start_models beyond MODEL_* (0-3)
PRIOR_FIRST_U = 4  # the blob's COL_FIRST_U, COL_FIRST_V where its model was measured [px]
PRIOR_FIRST_V = 5
N_PRIOR_COLUMNS = 6


@njit(cache=True, error_model="numpy")
def first_moments(levels, settings, patches, good, peaks, first_uv, n_markers):
    """first_uv (n, 2) <- per good blob the first moment sum(I o) / sum(I) [px] of the sent
    pixels above threshold (I = value - background) in the (2 r + 1)^2 window at its peak:
    every bright pixel is sent, so it does not depend on the unsent ones, and it moves
    with the blob (start_models)."""
    r = settings.window_radius_px
    p = patches.known.shape[1]
    for g in range(good.shape[0]):
        if not good[g]:
            continue
        c = g // n_markers
        thr, bg = levels.threshold_dn[c], levels.background_dn[c]
        known = patches.known[g]
        total = 0.0
        fu = 0.0
        fv = 0.0
        for i in range(p // 2 - r, p // 2 + r + 1):
            for j in range(p // 2 - r, p // 2 + r + 1):
                val = known[i, j]
                if val > thr:  # NaN (unsent) never is
                    total += val - bg
                    fu += (val - bg) * (j - p // 2)
                    fv += (val - bg) * (i - p // 2)
        first_uv[g, 0] = peaks[g, 0] + fu / total
        first_uv[g, 1] = peaks[g, 1] + fv / total


@njit(cache=True, error_model="numpy")
def start_models(models, on, priors, good, peaks, first_uv, n_markers):
    """Warm start: each good blob g with a prior model (priors (n, N_PRIOR_COLUMNS): its
    model and first moment where it was measured, e.g. in the last frame set; NaN = none)
    gets it, moved by the change of its first moment (first_uv (n, 2)), as its model when
    the moved centroid rounds to within 1 px of its peak; on[g] (once per peak pixel and
    camera) -> warm (n,) bool, the blobs started so."""
    n = good.shape[0]
    warm = np.zeros(n, np.bool_)
    params = models.params
    for g in range(n):
        if not good[g]:
            continue
        u = priors[g, MODEL_U] + first_uv[g, 0] - priors[g, PRIOR_FIRST_U]
        v = priors[g, MODEL_V] + first_uv[g, 1] - priors[g, PRIOR_FIRST_V]
        if not (abs(np.rint(u) - peaks[g, 0]) <= 1 and abs(np.rint(v) - peaks[g, 1]) <= 1):
            continue  # (NaN: no prior)
        warm[g] = True
        lo = (g // n_markers) * n_markers
        first = True
        for g2 in range(lo, g):
            if warm[g2] and peaks[g2, 0] == peaks[g, 0] and peaks[g2, 1] == peaks[g, 1]:
                first = False
                break
        on[g] = first
        params[g, MODEL_U] = u
        params[g, MODEL_V] = v
        params[g, MODEL_SIGMA] = priors[g, MODEL_SIGMA]
        params[g, MODEL_AMPLITUDE] = priors[g, MODEL_AMPLITUDE]
    model_tables(models, on)
    return warm


@njit(cache=True, error_model="numpy")
def measure_range(images, levels, settings, results, patches, peaks, models, todo, lo, hi,
                  rnd, on, last, warm):
    """One centroid pass of the blobs todo[lo:hi] (step 3): the first pass (rnd 0) reads
    unsent pixels at the fill level (or, for a blob with warm[g], as background + the
    models the pass started from), later ones as background + the models of the pass
    before (BlobModels, read only here); last[g] <- 0 for a cold blob whose windows read
    only sent pixels (rnd 0: later passes could not change it). A centroid whose windows
    leave the blob's patch is measured on a patch of +-3 r read afresh (the same pixels)."""
    n_markers = results.status.shape[1]
    r = settings.window_radius_px
    p = patches.known.shape[1]
    big = 6 * r + 1
    k = 2 * r + 1
    near = np.zeros(n_markers, np.int64)
    profiles = np.zeros((2, n_markers, max(p, big)))
    newton = np.empty((4, k))
    values = np.empty((p, p))
    signal = np.empty((p, p))
    big_known = np.empty((big, big))
    big_unsent = np.empty((big, big), np.bool_)
    big_values = np.empty((big, big))
    big_signal = np.empty((big, big))
    reach = models.radius_px + 3 * r + 2  # model box + window + two re-centrings
    out = np.zeros(N_COLUMNS)
    columns = results.columns
    params = models.params
    for idx in range(lo, hi):
        g = todo[idx]
        c = g // n_markers
        m = g - c * n_markers
        blo = c * n_markers
        use_model = rnd > 0 or warm[g]
        n_models = near_models(near, params, on, peaks, g, blo, blo + n_markers, reach) \
            if use_model else 0
        cam = CameraPass(c, levels.fill_dn[c], levels.background_dn[c],
                         levels.threshold_dn[c], levels.saturation_dn[c], use_model, n_models)
        pu, pv = peaks[g, 0], peaks[g, 1]
        if n_models:
            model_profiles(profiles, models, near, n_models, pu - p // 2, pv - p // 2, p)
        patch_pass(values, signal, patches.known[g], patches.unsent[g], cam, profiles)
        # the blob's last pass computes its moments (a cold blob without unsent pixels in
        # its patch may find in the first that it needs no other)
        moments = rnd == last[g] or (rnd == 0 and not warm[g] and not patches.unsent[g].any())
        if not blob_centroid(out, values, signal, newton, cam, pu, pv, k,
                             settings.window_sigma_px, settings.n_iterations, moments):
            read_known(big_known, big_unsent, camera_pixels(images, c), pu, pv)
            if n_models:
                model_profiles(profiles, models, near, n_models, pu - 3 * r, pv - 3 * r, big)
            patch_pass(big_values, big_signal, big_known, big_unsent, cam, profiles)
            blob_centroid(out, big_values, big_signal, newton, cam, pu, pv, k,
                          settings.window_sigma_px, settings.n_iterations, moments)
            out[COL_IN_PATCH] = 0.0
        for q in range(N_COLUMNS):
            columns[c, m, q] = out[q]
        if rnd == 0:
            if not warm[g] and out[COL_IN_PATCH] > 0 and not patches.unsent[g].any():
                last[g] = 0


@njit(cache=True, error_model="numpy")
def put_first_moments(columns, good, first_uv):
    """columns[..., COL_FIRST_U / V] <- first_uv of the good blobs."""
    n_markers = columns.shape[1]
    for g in range(good.shape[0]):
        if good[g]:
            columns[g // n_markers, g % n_markers, COL_FIRST_U] = first_uv[g, 0]
            columns[g // n_markers, g % n_markers, COL_FIRST_V] = first_uv[g, 1]


@njit(cache=True, error_model="numpy")
def pending(good, last, rnd, todo):
    """todo[:n] <- the blobs of pass rnd: the good ones whose last pass (last (n,) int64)
    is not before it -> n."""
    n = 0
    for g in range(good.shape[0]):
        if good[g] and rnd <= last[g]:
            todo[n] = g
            n += 1
    return n


@njit(cache=True, error_model="numpy")
def measure_blobs(images, levels, settings, results, patches, good, peaks, models, priors):
    """Step 3: centroids of the good blobs; the first pass reads unsent pixels at the
    fill level, each of the settings.impute_rounds passes after it as background + the
    models of the pass before. A blob whose windows read only sent pixels is measured
    once (later passes could not change it); one started from a prior model (start_models:
    priors (n, N_PRIOR_COLUMNS), NaN = none) is measured settings.warm_rounds + 1 times, the
    first with the prior for the unsent pixels."""
    n = good.shape[0]
    todo = np.empty(n, np.int64)
    on = np.zeros(n, np.bool_)  # the blob has a model
    first_uv = np.full((n, 2), np.nan)
    first_moments(levels, settings, patches, good, peaks, first_uv, results.status.shape[1])
    warm = start_models(models, on, priors, good, peaks, first_uv, results.status.shape[1])
    last = np.where(warm, settings.warm_rounds, settings.impute_rounds)  # last pass of each
    for rnd in range(settings.impute_rounds + 1):
        n_todo = pending(good, last, rnd, todo)
        if n_todo == 0:
            break
        if rnd > 0:
            update_models(models, on, results.columns, good, peaks, results.status.shape[1])
        measure_range(images, levels, settings, results, patches, peaks, models, todo, 0,
                      n_todo, rnd, on, last, warm)
    put_first_moments(results.columns, good, first_uv)


@njit(cache=True, error_model="numpy", parallel=True)
def measure_blobs_parallel(images, levels, settings, results, patches, good, peaks, models,
                           priors, n_chunks):
    """measure_blobs with each pass's blobs split into n_chunks chunks run in parallel
    (each blob reads the models of the pass before and writes only its own outputs: the
    same results as measure_blobs)."""
    n = good.shape[0]
    todo = np.empty(n, np.int64)
    on = np.zeros(n, np.bool_)
    first_uv = np.full((n, 2), np.nan)
    first_moments(levels, settings, patches, good, peaks, first_uv, results.status.shape[1])
    warm = start_models(models, on, priors, good, peaks, first_uv, results.status.shape[1])
    last = np.where(warm, settings.warm_rounds, settings.impute_rounds)  # last pass of each
    for rnd in range(settings.impute_rounds + 1):
        n_todo = pending(good, last, rnd, todo)
        if n_todo == 0:
            break
        if rnd > 0:
            update_models(models, on, results.columns, good, peaks, results.status.shape[1])
        for ch in prange(n_chunks):
            lo, hi = chunk_bounds(n_todo, n_chunks, ch)
            measure_range(images, levels, settings, results, patches, peaks, models, todo, lo,
                          hi, rnd, on, last, warm)
    put_first_moments(results.columns, good, first_uv)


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
def tile_windows_kernel(images, tile_cam, origins_px, levels, pred, settings, results,
                        patches, priors, n_threads):
    """All cameras and markers of one frame set: peak search, checks, centroid passes,
    statuses (irtrack.detect.windows.detect_windows's, on tiles; the centroids of
    irtrack.detect.object_frame.detect_object_frame, imputation included).

    images TileImages, its lut all -1: filled here from tile_cam (n_tiles,) int64 (the
    camera of each tile) and origins_px (n_tiles, 2) int64 (u0, v0), restored on return;
    levels CameraLevels; pred (n_cams, n_markers, 2) predicted (u, v) [px], NaN = none;
    settings KernelSettings; results WindowResults (written); patches PatchScratch;
    priors (n_cams * n_markers, N_PRIOR_COLUMNS) prior blob models (NaN = none:
    start_models);
    n_threads: 1 = serial, else the windows and blobs are split over that many threads
    (the same results: every window and blob is computed alone).
    """
    t = images.tile_px
    n_cams, n_markers = pred.shape[0], pred.shape[1]
    for b in range(images.tiles.shape[0]):
        images.lut[tile_cam[b], origins_px[b, 1] // t, origins_px[b, 0] // t] = b
    n = n_cams * n_markers
    good = np.zeros(n, np.bool_)
    peaks = np.zeros((n, 2), np.int64)
    models = new_models(n, settings.window_radius_px + IMPUTE_EXTRA_PX)
    if n_threads > 1:
        find_blobs_parallel(images, levels, pred, settings, results, patches, good, peaks,
                            n_threads)
        measure_blobs_parallel(images, levels, settings, results, patches, good, peaks, models,
                               priors, n_threads)
    else:
        find_blobs(images, levels, pred, settings, results, patches, good, peaks)
        measure_blobs(images, levels, settings, results, patches, good, peaks, models, priors)
    finish_statuses(images, settings, results, good, peaks)
    for b in range(images.tiles.shape[0]):
        images.lut[tile_cam[b], origins_px[b, 1] // t, origins_px[b, 0] // t] = -1
