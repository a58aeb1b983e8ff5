"""The centroid passes of the tracking-window kernel: blob models, warm start, imputation.

Step 3 of irtrack.detect.tiles.tile_kernel for the good blobs of a frame set (their peak pixels
and the sent pixels of their patches, irtrack.detect.tiles.tile_kernel.PatchScratch): the
centroid of irtrack.detect.tiles.tile_centroid.blob_centroid in passes, the pixels of unsent
tiles read as the fill level in the first pass and as background + the Gaussian models of
the camera's blobs (irtrack.detect.tiles.tile_pixels.BlobModels) of the pass before in the
`impute_rounds` passes after it (irtrack.detect.object_frame.detect_object_frame's
imputation); a blob whose windows read only sent pixels is measured once. With prior
models (a blob's model in the last set, `start_models`) a blob is measured `warm_rounds` +
1 times, the first with the prior. Results go to WindowResults.columns (COL_*).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from irtrack.detect.tiles.tile_centroid import (
    COL_AMPLITUDE,
    COL_FIRST_U,
    COL_FIRST_V,
    COL_IN_PATCH,
    COL_OK,
    COL_SIGMA,
    COL_U,
    COL_V,
    N_COLUMNS,
    blob_centroid,
)
from irtrack.detect.tiles.tile_pixels import (
    MODEL_AMPLITUDE,
    MODEL_SIGMA,
    MODEL_U,
    MODEL_V,
    CameraPass,
    camera_pixels,
    model_profiles,
    model_tables,
    patch_pass,
    read_known,
)


@njit(cache=True, error_model="numpy")
def chunk_bounds(n, n_chunks, ch):
    """Items lo .. hi - 1 of chunk ch when n items are split into n_chunks contiguous
    chunks of sizes differing by at most one."""
    return (ch * n) // n_chunks, ((ch + 1) * n) // n_chunks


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
def start_passes(levels, settings, results, patches, good, peaks, models, priors):
    """What the centroid passes of measure_blobs start from: todo (n,) scratch of the blobs
    of a pass, on (n,) the blob has a model, first_uv (n, 2) its first moments, warm (n,) it
    starts from a prior model, last (n,) its last pass."""
    n = good.shape[0]
    todo = np.empty(n, np.int64)
    on = np.zeros(n, np.bool_)
    first_uv = np.full((n, 2), np.nan)
    first_moments(levels, settings, patches, good, peaks, first_uv, results.status.shape[1])
    warm = start_models(models, on, priors, good, peaks, first_uv, results.status.shape[1])
    last = np.where(warm, settings.warm_rounds, settings.impute_rounds)
    return todo, on, first_uv, warm, last


@njit(cache=True, error_model="numpy")
def measure_blobs(images, levels, settings, results, patches, good, peaks, models, priors):
    """Step 3: centroids of the good blobs; the first pass reads unsent pixels at the
    fill level, each of the settings.impute_rounds passes after it as background + the
    models of the pass before. A blob whose windows read only sent pixels is measured
    once (later passes could not change it); one started from a prior model (start_models:
    priors (n, N_PRIOR_COLUMNS), NaN = none) is measured settings.warm_rounds + 1 times, the
    first with the prior for the unsent pixels."""
    todo, on, first_uv, warm, last = start_passes(levels, settings, results, patches, good,
                                                  peaks, models, priors)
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
    todo, on, first_uv, warm, last = start_passes(levels, settings, results, patches, good,
                                                  peaks, models, priors)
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
