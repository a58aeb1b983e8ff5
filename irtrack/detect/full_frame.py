"""Full-frame detection: one grey frame -> Detections (the search that acquires markers).

Takes a grey frame ((h, w) uint8/uint16, pixels OpenCV (u, v) = (column, row)) and
gives `Detections`: (n, 2) subpixel centroids [px], area [px], peak above background
[DN], roundness and FLAG_* bits, sorted by v then u (Sun et al. 2022, Sec. II-B:
threshold then opening / closing, blob centroids). The stages:

1. levels: background, noise and threshold (irtrack.detect.levels);
2. seeds: bright pixels, 2 x 2 opening, grouping on a coarse grid, each group's peak
   pixel (irtrack.detect.seeds);
3. groups that reach beyond +-window_radius_px of their peak or are elongated take the
   careful path: merged-LED test and split (irtrack.detect.merged);
4. the other groups' peaks seed the centroid (irtrack.detect.centroid), all in one
   vectorised batch.
"""

from __future__ import annotations

import numpy as np

from irtrack.detect.centroid import centroid_windows
from irtrack.detect.levels import DetectorConfig, Levels, check_image, estimate_levels
from irtrack.detect.merged import resolve_group
from irtrack.detect.seeds import Group, bright_points, cluster_points, group_stats, with_extra
from irtrack.records.detections import Detections
from irtrack.records.errors import FrameError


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


def detect_groups(image, levels: Levels, cfg: DetectorConfig, camera: str) -> Group:
    """Bright pixels of one frame -> its Group: the peak pixels of the simple blobs and
    the finished observations of merged or large ones (`Levels` given, not estimated)."""
    group = Group([], [])
    lin = bright_points(image, levels, cfg, camera)
    if len(lin) == 0:
        return group
    w = image.shape[1]
    pts = np.stack([lin % w, lin // w], axis=1)
    g = image.reshape(-1)[lin].astype(np.float64)
    lab = cluster_points(pts, image.shape, cfg.cluster_cell_px)
    peak_idx, umin, umax, vmin, vmax, roundness, order, starts = group_stats(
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
        resolve_group(image, levels, cfg, (umin[i], vmin[i], umax[i], vmax[i]), members, group)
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
    extra = []
    for i, grp in enumerate(groups):
        off = np.zeros(2) if offsets is None else np.asarray(offsets[i], np.float64)
        extra += [(np.asarray(obs[0], np.float64) + off, *obs[1:]) for obs in grp.extra]
    uv, area, peak, roundness, flags = with_extra(extra, uv, area, peak, roundness, flags)
    order = np.lexsort((uv[:, 0], uv[:, 1])) if len(uv) else np.zeros(0, np.int64)
    return Detections(camera, uv[order], area[order], peak[order], roundness[order], flags[order])
