"""The numpy twin of the compiled tracking windows (irtrack.detect.windows.detect_windows):
the same algorithm over all windows of all cameras at once, as numpy array operations."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from irtrack.detect.centroid import Patches, centroid_windows
from irtrack.detect.levels import DetectorConfig, Levels, check_image
from irtrack.detect.windows import (
    AMBIGUOUS,
    FOUND,
    LOST,
    NO_PREDICTION,
    WindowDetections,
    window_predictions,
)

from ._opening import opened_mask


def detect_windows_numpy(images: Sequence[np.ndarray], predictions_uv_px: np.ndarray,
                         levels: Sequence[Levels], config: DetectorConfig | None = None,
                         search_radius_px: int = 4) -> WindowDetections:
    """irtrack.detect.windows.detect_windows (same arguments, same steps; images without
    None), vectorised over all windows of all cameras: the reference the tests compare the
    compiled kernel with. Its centroid is irtrack.detect.centroid.centroid_windows."""
    cfg = config or DetectorConfig()
    n_cams = len(images)
    pred = window_predictions(predictions_uv_px, n_cams, levels, search_radius_px)
    images = [check_image(img, str(c)) for c, img in enumerate(images)]
    n_markers = pred.shape[1]
    r = cfg.window_radius_px
    status = np.full((n_cams, n_markers), NO_PREDICTION, dtype=np.int8)
    uv = np.full((n_cams, n_markers, 2), np.nan)
    area = np.full((n_cams, n_markers), np.nan)
    peak_dn = np.full((n_cams, n_markers), np.nan)
    roundness = np.full((n_cams, n_markers), np.nan)
    flags = np.zeros((n_cams, n_markers), dtype=np.uint8)
    peak_px = np.full((n_cams, n_markers, 2), np.nan)

    bg = np.array([lv.background_dn for lv in levels])
    thr = np.array([lv.threshold_dn for lv in levels])
    sat = np.array([lv.saturation_dn for lv in levels])
    # 1. search windows of every camera, stacked
    size = np.array([img.shape[::-1] for img in images], dtype=np.float64)  # (n_cams, 2) w, h
    with np.errstate(invalid="ignore"):
        ok = ((pred > -0.5) & (pred < size[:, None, :] - 0.5)).all(axis=2)  # NaN -> False
    cam_of, marker_of = np.nonzero(ok)  # camera-major: windows of a camera are contiguous
    centres = np.rint(pred[cam_of, marker_of]).astype(np.int64)
    if len(centres) == 0:
        return WindowDetections(uv, area, peak_dn, roundness, flags, status, peak_px)
    status[cam_of, marker_of] = LOST

    s = search_radius_px
    cr = r + 2
    n = len(centres)
    search = Patches(images, cam_of, centres, s)
    values, valid = search.values, search.valid
    bright = valid & (values > thr[cam_of, None, None])
    opened = opened_mask(bright)
    # the opening of the search window's outer ring is incomplete: the check below
    # repeats it on a larger window around the peak
    score = np.where(opened, values, -1.0).reshape(n, -1)
    best = np.argmax(score, axis=1)  # first maximum in raster order
    has = score[np.arange(n), best] >= 0
    k = 2 * s + 1
    peaks = centres + np.stack([best % k - s, best // k - s], axis=1)
    # 2. check window around the peak: whole blob inside, same peak, round
    hi = np.flatnonzero(has)
    patches = Patches(images, cam_of[hi], peaks[hi], cr)  # also the centroid's pixels
    cv, cvalid = patches.values, patches.valid
    cbright = cvalid & (cv > thr[cam_of[hi], None, None])
    copen = opened_mask(cbright)[:, 1:-1, 1:-1]  # exact opening within +-(r+1)
    inner = np.zeros((2 * cr - 1, 2 * cr - 1), dtype=bool)
    inner[1:-1, 1:-1] = True  # +-r around the peak
    extends = (copen & ~inner).any(axis=(1, 2))
    cval = cv[:, 1:-1, 1:-1]
    inner_score = np.where(copen & inner, cval, -1.0).reshape(len(cv), -1)
    best2 = np.argmax(inner_score, axis=1)
    m = 2 * cr - 1
    same_peak = best2 == (m * m) // 2
    good = np.zeros(n, dtype=bool)
    good[hi] = ~extends & same_peak
    # 3. centroids of the good ones, all cameras in one batch; an elongated blob (a
    # merge?) is left to the full frame, as its search would (a single elongated LED
    # gets the same centroid there)
    g = np.flatnonzero(good)
    blobs = centroid_windows(images, cam_of[g], peaks[g], bg, thr, sat, cfg, patches,
                             np.flatnonzero(good[hi]))
    elongated = blobs.roundness < cfg.merge_roundness
    good[g[elongated]] = False
    amb = has & ~good
    status[cam_of[amb], marker_of[amb]] = AMBIGUOUS
    ci, mi = cam_of[g], marker_of[g]
    no_signal = ~blobs.ok & ~elongated
    status[ci[no_signal], mi[no_signal]] = LOST
    okb = blobs.ok & ~elongated
    ci, mi = ci[okb], mi[okb]
    status[ci, mi] = FOUND
    uv[ci, mi] = blobs.uv_px[okb]
    area[ci, mi] = blobs.area_px[okb]
    peak_dn[ci, mi] = blobs.peak_dn[okb]
    roundness[ci, mi] = blobs.roundness[okb]
    flags[ci, mi] = blobs.flags[okb]
    peak_px[ci, mi] = peaks[g][okb]
    return WindowDetections(uv, area, peak_dn, roundness, flags, status, peak_px)
