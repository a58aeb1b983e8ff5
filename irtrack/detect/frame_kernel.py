"""Whole grey frames in compiled code: the tracking windows, and the centroids of the
full search.

Takes one camera's (h, w) uint8/uint16 frame (pixels OpenCV (u, v) = (column, row)), its
(n_markers, 2) predicted pixels (u, v) [px] (NaN = none), its grey levels [DN] and the
settings; gives per marker a status (FOUND, NO_PREDICTION, LOST, AMBIGUOUS), the peak
pixel, the centroid [px], area [px], peak above background [DN], roundness and FLAG_*
bits, in one compiled call (`camera_windows`), by the steps of the numpy twin the tests
hold it to (tests/irtrack/detect/_windows_numpy.py):

1. the brightest pixel of the 2 x 2-opened bright mask in the search window (+-s around
   the rounded prediction), first in raster order on ties;
2. a check window of +-(r + 2) around it must show the whole blob (no opened pixel on
   the ring at r + 1; the opening exact there) and the same peak (the first brightest
   opened pixel within +-r);
3. the centroid of irtrack.detect.tiles.tile_centroid.blob_centroid (`centroid_at`) on the
   pixels within +-(r + 2) of the peak, or within +-3 r where its windows leave those
   (pixels beyond the frame read 0 and are never bright, as
   irtrack.detect.centroid.gather_windows gives them);
4. statuses: AMBIGUOUS when elongated (roundness < merge_roundness), LOST without a valid
   centroid, else FOUND.

Steps 1, 2 and 4 decide as the numpy twin does; step 3 sums in loops where the twin uses
matrix products, so the centroids agree to rounding (tests/irtrack/detect/test_windows.py).
The full search (irtrack.detect.full_frame) measures its simple blobs with the same
centroid (`peak_centroids`), so a blob gets the same numbers in both.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from irtrack.detect.tiles.tile_centroid import (
    COL_AREA,
    COL_OK,
    COL_PEAK,
    COL_ROUNDNESS,
    COL_SATURATED,
    COL_U,
    COL_V,
    N_COLUMNS,
    blob_centroid,
)
from irtrack.detect.tiles.tile_pixels import CameraPass, bright_rows, brightest_opened
from irtrack.records.detections import FLAG_EDGE, FLAG_SATURATED

# status of one (camera, marker) window
FOUND = 0  # an isolated blob: centroid valid
NO_PREDICTION = 1  # no prediction given (NaN) or outside the image
LOST = 2  # no blob in the search window
AMBIGUOUS = 3  # blob larger than the centroid window, elongated or cut: use full frame


@njit(cache=True, error_model="numpy")
def read_window(image, cu, cv, values, signal, background_dn):
    """values (k, k) <- the grey levels [DN] of the window centred at pixel (cu, cv), 0
    beyond the frame; signal (k, k) <- values - background_dn there, 0 beyond."""
    h, w = image.shape
    k = values.shape[0]
    r = k // 2
    for i in range(k):
        y = cv - r + i
        for j in range(k):
            x = cu - r + j
            if 0 <= y < h and 0 <= x < w:
                val = float(image[y, x])
                values[i, j] = val
                signal[i, j] = val - background_dn
            else:
                values[i, j] = 0.0
                signal[i, j] = 0.0


@njit(cache=True, error_model="numpy")
def write_blob(out, b, h, w, edge_px, uv, area, peak_dn, roundness, flags):
    """Row b of the outputs <- the blob_centroid result out (N_COLUMNS,) of an (h, w) frame:
    uv [px], area [px], peak_dn [DN], roundness, flags FLAG_SATURATED / FLAG_EDGE (centroid
    u or v < edge_px or > size - 1 - edge_px)."""
    u = out[COL_U]
    v = out[COL_V]
    uv[b, 0] = u
    uv[b, 1] = v
    area[b] = out[COL_AREA]
    peak_dn[b] = out[COL_PEAK]
    roundness[b] = out[COL_ROUNDNESS]
    f = FLAG_SATURATED if out[COL_SATURATED] > 0 else 0
    if u < edge_px or v < edge_px or u > w - 1 - edge_px or v > h - 1 - edge_px:
        f |= FLAG_EDGE
    flags[b] = f


@njit(cache=True, error_model="numpy")
def camera_windows(image, pred, background_dn, threshold_dn, saturation_dn, search_radius_px,
                   window_radius_px, window_sigma_px, n_iterations, merge_roundness, edge_px,
                   status, uv, area, peak_dn, roundness, flags, peak_px, first):
    """Steps 1-4 for every marker of one camera.

    image (h, w); pred (n, 2) float64 [px]; levels [DN]; edge_px: FLAG_EDGE margin [px]
    (centroid u or v < edge_px or > size - 1 - edge_px). Outputs, the rows of one camera
    of WindowDetections' arrays: status (n,) int8; uv (n, 2) [px], area (n,) [px],
    peak_dn (n,) [DN], roundness (n,), peak_px (n, 2) float64, NaN unless FOUND; flags
    (n,) uint8 FLAG_SATURATED / FLAG_EDGE bits, 0 unless FOUND; first (n,) bool, FOUND
    and the first window of its peak pixel."""
    h, w = image.shape
    s = search_radius_px
    r = window_radius_px
    k = 2 * r + 1
    ks = 2 * s + 1
    kc = 2 * (r + 2) + 1
    big = 6 * r + 1
    search_v = np.empty((ks, ks))
    search_s = np.empty((ks, ks))
    check_v = np.empty((kc, kc))
    check_s = np.empty((kc, kc))
    values = np.empty((big, big))
    signal = np.empty((big, big))
    rows = np.zeros((2, max(ks, kc)), np.int64)
    newton = np.empty((4, k))
    out = np.zeros(N_COLUMNS)
    ring = (1 << 1) | (1 << (kc - 2))  # columns at +-(r + 1)
    inner = ((1 << (kc - 2)) - 1) & ~3  # columns within +-r
    for m in range(pred.shape[0]):
        first[m] = False
        flags[m] = 0
        uv[m, 0] = uv[m, 1] = area[m] = peak_dn[m] = roundness[m] = np.nan
        peak_px[m, 0] = peak_px[m, 1] = np.nan
        pu = pred[m, 0]
        pv = pred[m, 1]
        if not (pu > -0.5 and pu < w - 0.5 and pv > -0.5 and pv < h - 0.5):
            status[m] = NO_PREDICTION
            continue
        status[m] = LOST
        cu = int(np.rint(pu))
        cv = int(np.rint(pv))
        # 1. brightest opened pixel of the search window
        read_window(image, cu, cv, search_v, search_s, background_dn)
        bright_rows(search_v, threshold_dn, rows)
        best, bi, bj = brightest_opened(search_v, rows)
        if best < 0:
            continue
        qu = cu + bj - s
        qv = cv + bi - s
        # 2. the whole blob within +-r of the peak, which is its first brightest pixel
        read_window(image, qu, qv, check_v, check_s, background_dn)
        bright_rows(check_v, threshold_dn, rows)
        good = ((rows[1, 1] | rows[1, kc - 2]) & (inner | ring)) == 0
        peak = check_v[kc // 2, kc // 2]
        for i in range(2, kc - 2):
            if not good:
                break
            bits = rows[1, i]
            if bits & ring:
                good = False
            bits &= inner
            for j in range(2, kc - 2):
                if bits >> j & 1:
                    val = check_v[i, j]
                    before = i < kc // 2 or (i == kc // 2 and j < kc // 2)
                    if val > peak or (val == peak and before):
                        good = False
        if not good:
            status[m] = AMBIGUOUS
            continue
        # 3. the centroid
        centroid_at(image, qu, qv, background_dn, threshold_dn, saturation_dn, r,
                    window_sigma_px, n_iterations, check_v, check_s, values, signal, newton,
                    out)
        # 4. status
        if out[COL_ROUNDNESS] < merge_roundness:
            status[m] = AMBIGUOUS
            continue
        if out[COL_OK] == 0.0:
            continue
        status[m] = FOUND
        write_blob(out, m, h, w, edge_px, uv, area, peak_dn, roundness, flags)
        peak_px[m, 0] = qu
        peak_px[m, 1] = qv
        first[m] = True
        for e in range(m):
            if first[e] and peak_px[e, 0] == qu and peak_px[e, 1] == qv:
                first[m] = False
                break


@njit(cache=True, error_model="numpy")
def centroid_at(image, qu, qv, background_dn, threshold_dn, saturation_dn, window_radius_px,
                window_sigma_px, n_iterations, patch_v, patch_s, values, signal, newton, out):
    """out (N_COLUMNS,) <- blob_centroid of the blob with the peak pixel (qu, qv), read on
    the patch (patch_v, patch_s: (P, P) scratch, P >= 2 r + 1), or where its windows leave
    it on values, signal ((6 r + 1, 6 r + 1) scratch); newton (4, 2 r + 1) scratch."""
    cam = CameraPass(0, background_dn, background_dn, threshold_dn, saturation_dn, False, 0)
    k = 2 * window_radius_px + 1
    read_window(image, qu, qv, patch_v, patch_s, background_dn)
    if not blob_centroid(out, patch_v, patch_s, newton, cam, qu, qv, k, window_sigma_px,
                         n_iterations, True):
        read_window(image, qu, qv, values, signal, background_dn)
        blob_centroid(out, values, signal, newton, cam, qu, qv, k, window_sigma_px,
                      n_iterations, True)


@njit(cache=True, error_model="numpy")
def peak_centroids(image, peaks_px, background_dn, threshold_dn, saturation_dn,
                   window_radius_px, window_sigma_px, n_iterations, edge_px, uv, area, peak_dn,
                   roundness, flags, ok):
    """The centroids of blobs seeded at their peak pixels peaks_px (n, 2) int64 (u, v) of
    one frame (irtrack.detect.centroid.centroid_windows's, to rounding): uv (n, 2) [px],
    area (n,) [px], peak_dn (n,) [DN], roundness (n,), flags (n,) uint8 FLAG_SATURATED /
    FLAG_EDGE, ok (n,) bool (False: no valid centroid, drop)."""
    h, w = image.shape
    r = window_radius_px
    k = 2 * r + 1
    p = 2 * (r + 2) + 1
    patch_v = np.empty((p, p))
    patch_s = np.empty((p, p))
    values = np.empty((6 * r + 1, 6 * r + 1))
    signal = np.empty((6 * r + 1, 6 * r + 1))
    newton = np.empty((4, k))
    out = np.zeros(N_COLUMNS)
    for b in range(peaks_px.shape[0]):
        centroid_at(image, peaks_px[b, 0], peaks_px[b, 1], background_dn, threshold_dn,
                    saturation_dn, r, window_sigma_px, n_iterations, patch_v, patch_s, values,
                    signal, newton, out)
        write_blob(out, b, h, w, edge_px, uv, area, peak_dn, roundness, flags)
        ok[b] = out[COL_OK] > 0
