"""Object-mode detection: the sparse tiles of one camera's frame -> Detections.

Takes an `ObjectFrame` (irtrack.records.frames: (n, t, t) uint8/uint16 tiles of the sensor
that hold LED light, their (n, 2) origins (u0, v0) [px], the background level of the
pixels not sent [DN]) and gives `Detections` in sensor pixels (u, v) [px], as the full
frame's search would (irtrack.detect.full_frame), with the same centroid code.

Groups of touching tiles are pasted, each with a margin of background, into one small
mosaic image, detected there, and mapped back to sensor pixels. Unsent tiles hide the
faint rim of a blob near a tile border, which pulls the centroid inwards, so the
pixels of unsent tiles near each blob are filled with its fitted Gaussian model
(`impute`) and the blob re-measured, `DetectorConfig.object_impute_rounds` times.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from irtrack.detect.centroid import Blobs, centroid_windows
from irtrack.detect.full_frame import detect_groups
from irtrack.detect.levels import DetectorConfig, Levels, check_image, dtype_max
from irtrack.detect.seeds import cluster_points, with_extra
from irtrack.records.detections import FLAG_EDGE, Detections
from irtrack.records.errors import FrameError
from irtrack.records.frames import ObjectFrame

IMPUTE_EXTRA_PX = 3  # a blob's model reaches rint(centroid) +- (window_radius_px + this) [px]


def object_frame_levels(frame: ObjectFrame, config: DetectorConfig | None = None) -> Levels:
    """Levels of an object-mode frame: background = frame.background_dn (or the
    config's), noise = RMS about it of the tile pixels within +-max(4 * 1.4826 * MAD, 3)
    DN (the unlit pixels of the tiles) [DN]."""
    cfg = config or DetectorConfig()
    sat = cfg.saturation_dn if cfg.saturation_dn is not None else dtype_max(frame.tiles.dtype)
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
    _, tile_label = np.unique(cluster_points(cell, (grid_h, grid_w), 1), return_inverse=True)
    n_groups = int(tile_label.max()) + 1
    gx0 = np.full(n_groups, grid_w)
    gy0 = np.full(n_groups, grid_h)
    gx1 = np.zeros(n_groups, np.int64)
    gy1 = np.zeros(n_groups, np.int64)
    np.minimum.at(gx0, tile_label, cell[:, 0])
    np.minimum.at(gy0, tile_label, cell[:, 1])
    np.maximum.at(gx1, tile_label, cell[:, 0])
    np.maximum.at(gy1, tile_label, cell[:, 1])
    # a margin of whole cells, so that the mosaic's grid of cluster cells (seeds.cluster_points)
    # is the sensor's when tiles are whole cells: the groups do not depend on the layout
    cell = cfg.cluster_cell_px
    margin = -(-(cfg.window_radius_px + 2) // cell) * cell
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
        image = impute(mosaic, known, blobs, levels.background_dn,
                       cfg.window_radius_px + IMPUTE_EXTRA_PX)
        blobs = centroid_windows([image], zero, peaks, *lv, cfg)
    uv = blobs.uv_px[blobs.ok]
    keep = blobs.ok
    area, peak, rnd, flags = (blobs.area_px[keep], blobs.peak_dn[keep], blobs.roundness[keep],
                              blobs.flags[keep])
    uv, area, peak, rnd, flags = with_extra(group.extra, uv, area, peak, rnd, flags)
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


def impute(mosaic, known, blobs: Blobs, background_dn: float, radius_px: int) -> np.ndarray:
    """(h, w) float64 copy of `mosaic` ((h, w) grey levels [DN]) with its unknown pixels
    (known (h, w) bool False) set to background_dn + the sum of the Gaussian models

        A exp(-(u - u_c)^2 / 2 s^2) exp(-(v - v_c)^2 / 2 s^2)

    of the valid blobs (Blobs.ok: uv_px, sigma_px s, amplitude_dn A), each over
    rint(centroid) +- radius_px [px]."""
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
