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
4. the other groups' peaks seed the centroid of irtrack.detect.centroid, in compiled code
   (irtrack.detect.frame_kernel.peak_centroids: the tracking windows' centroid).
"""

from __future__ import annotations

import math

import numpy as np

from irtrack.detect.frame_kernel import peak_centroids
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
    return _finish(image, levels, group, cfg, camera)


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


def _finish(image, levels: Levels, group: Group, cfg: DetectorConfig, camera: str) -> Detections:
    """Centroids of the simple blobs (irtrack.detect.frame_kernel.peak_centroids) + the
    merged observations -> Detections, sorted by v then u."""
    peaks = (np.concatenate(group.peaks) if group.peaks else np.zeros((0, 2))).astype(np.int64)
    n = len(peaks)
    uv, area, peak, roundness = np.empty((n, 2)), np.empty(n), np.empty(n), np.empty(n)
    flags, ok = np.empty(n, np.uint8), np.empty(n, bool)
    peak_centroids(image, peaks, float(levels.background_dn), float(levels.threshold_dn),
                   float(levels.saturation_dn), cfg.window_radius_px, float(cfg.window_sigma_px),
                   cfg.n_iterations, float(math.ceil(3.0 * cfg.window_sigma_px)), uv, area, peak,
                   roundness, flags, ok)
    extra = [(np.asarray(obs[0], np.float64), *obs[1:]) for obs in group.extra]
    uv, area, peak, roundness, flags = with_extra(extra, uv[ok], area[ok], peak[ok],
                                                  roundness[ok], flags[ok])
    order = np.lexsort((uv[:, 0], uv[:, 1])) if len(uv) else np.zeros(0, np.int64)
    return Detections(camera, uv[order], area[order], peak[order], roundness[order], flags[order])
