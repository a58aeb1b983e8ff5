"""Bright pixels of a frame, their 2 x 2 opening, and their grouping into blobs.

Takes a grey frame ((h, w) uint8/uint16, pixels (u, v) = (column, row)) and its
`Levels` [DN]; gives the opened bright pixels as (m,) int64 linear indices v * w + u
(`bright_points`), their group labels on a coarse grid (`cluster_points`), and per
group the peak pixel, bounding box [px] and roundness (`group_stats`):

1. `cv2.threshold` + `cv2.findNonZero` on the even rows only (every 2 x 2 block has a
   pixel there): the sparse list of bright "seed" pixels;
2. opening with a 2 x 2 square, evaluated exactly on the seeds' neighbourhoods only (in
   compiled code, `opened_seed_points`): a pixel stays if one 2 x 2 block of bright
   pixels holds it, so hot pixels and noise excursions go, any LED blob of >= 2 x 2
   pixels stays;
3. grouping of the opened pixels into blobs on a coarse grid of `cluster_cell_px` cells
   (8-connected cells): this is the closing, it joins fragments of one blob closer than
   a cell. The peak of a group is its brightest opened pixel, first in raster order on
   ties; it seeds the centroid (irtrack.detect.centroid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from irtrack.detect.levels import DetectorConfig, Levels, dtype_max
from irtrack.records.errors import FrameError


def bright_points(image: np.ndarray, levels: Levels, cfg: DetectorConfig, camera: str):
    """(m,) int64 linear indices v * w + u of the bright pixels that survive the 2 x 2
    opening, each once (not sorted).

    Every 2 x 2 block spans an even row, so the even rows alone (half the memory
    traffic) give a bright "seed" pixel of every block; an opened pixel is a seed or
    the pixel just above or below one in the same column. Each seed evaluates the
    opening exactly, on its 5 x 3 neighbourhood, for itself, the pixel below, and the
    pixel above unless that one belongs to the seed two rows up.
    """
    h, w = image.shape
    thr = math.floor(levels.threshold_dn)
    if thr >= dtype_max(image.dtype):
        return np.zeros(0, np.int64)
    _, mask = cv2.threshold(image[::2], thr, 1, cv2.THRESH_BINARY)
    seeds = cv2.findNonZero(mask)
    if seeds is None:
        return np.zeros(0, np.int64)
    n_seeds = len(seeds)
    if 2 * n_seeds > cfg.max_bright_fraction * h * w:
        raise FrameError(
            f"camera '{camera}': {100.0 * 2 * n_seeds / (h * w):.1f} % of pixels are above the"
            f" threshold {levels.threshold_dn:.1f} DN (background {levels.background_dn:.1f} DN,"
            f" limit {100.0 * cfg.max_bright_fraction:.1f} %): the frame is over-exposed or the"
            " threshold too low; lower the exposure / LED intensity or set"
            " DetectorConfig.threshold_dn")
    out = np.empty(3 * n_seeds, np.int64)
    return out[: opened_seed_points(image, seeds.reshape(-1, 2), float(levels.threshold_dn), out)]


@njit(cache=True, error_model="numpy")
def opened_seed_points(image, seeds, threshold_dn, out):
    """bright_points's opening on the seeds (n, 2) int (u, row of the even rows) of a
    frame: out <- the linear indices of the opened pixels, per seed the pixel above, the
    seed and the pixel below, in that order -> how many. A pixel beyond the frame is dark."""
    h, w = image.shape
    m = 0
    for q in range(seeds.shape[0]):
        u = seeds[q, 0]
        v = 2 * seeds[q, 1]
        bright = 0  # bit 3 i + j: pixel (u - 1 + j, v - 2 + i) is bright, i < 5, j < 3
        for i in range(5):
            y = v - 2 + i
            if y < 0 or y >= h:
                continue
            for j in range(3):
                x = u - 1 + j
                if 0 <= x < w and image[y, x] > threshold_dn:
                    bright |= 1 << (3 * i + j)
        # block of rows (i, i + 1), columns (j, j + 1) holding column 1 (the seed's)
        col_block = 0  # bit i: such a block of rows i, i + 1 is all bright
        for i in range(4):
            pair = (bright >> (3 * i)) & (bright >> (3 * i + 3)) & 7  # rows i, i + 1 bright
            if (pair & 3) == 3 or (pair & 6) == 6:
                col_block |= 1 << i
        lin = v * w + u
        # the pixel above, unless it is the "below" of the seed two rows up (bit 1 bright)
        if (col_block & 1 or col_block & 2) and not bright & 2:
            out[m] = lin - w
            m += 1
        if col_block & 2 or col_block & 4:
            out[m] = lin
            m += 1
        if col_block & 4 or col_block & 8:
            out[m] = lin + w
            m += 1
    return m


@dataclass
class Group:
    """Blobs of one image on their way to centroids.

    peaks: (k, 2) int64 arrays of the peak pixels (u, v) [px] of simple blobs, whose
    centroid is still to be measured; extra: finished observations of merged or large
    blobs, tuples ((u_px, v_px), area_px, peak_dn, roundness, flags).
    """

    peaks: list
    extra: list


def with_extra(extra: list, uv, area, peak, roundness, flags) -> tuple:
    """The observations uv (n, 2) [px], area (n,) [px], peak (n,) [DN], roundness (n,), flags
    (n,) uint8 with the finished ones of `extra` (Group.extra tuples) appended after them."""
    if not extra:
        return uv, area, peak, roundness, flags
    e = np.array([obs[1:] for obs in extra], dtype=np.float64)
    return (np.concatenate([uv, np.array([obs[0] for obs in extra], np.float64)]),
            np.concatenate([area, e[:, 0]]), np.concatenate([peak, e[:, 1]]),
            np.concatenate([roundness, e[:, 2]]),
            np.concatenate([flags, e[:, 3].astype(np.uint8)]))


def cluster_points(pts: np.ndarray, shape, cell: int) -> np.ndarray:
    """Group label (m,) of each opened pixel: 8-connected cells of a coarse grid.

    Connected components of the few occupied cells by label propagation with pointer
    jumping (a handful of rounds for LED-sized groups).
    """
    h, w = shape
    stride = (w + cell - 1) // cell + 1  # one empty column: no wrap between rows
    cell_id = (pts[:, 1] // cell) * stride + pts[:, 0] // cell
    ids, inverse = np.unique(cell_id, return_inverse=True)
    n = len(ids)
    if n == 1:
        return np.zeros(len(pts), np.int64)
    src, dst = [], []
    for off in (1, stride - 1, stride, stride + 1):
        q = ids + off
        pos = np.minimum(np.searchsorted(ids, q), n - 1)
        hit = ids[pos] == q
        src.append(np.flatnonzero(hit))
        dst.append(pos[hit])
    src = np.concatenate(src)
    dst = np.concatenate(dst)
    labels = np.arange(n)
    while len(src):
        low = np.minimum(labels[src], labels[dst])
        new = labels.copy()
        np.minimum.at(new, src, low)
        np.minimum.at(new, dst, low)
        new = new[new]
        if np.array_equal(new, labels):
            break
        labels = new
    return labels[inverse]


def group_stats(pts, g, lab, background, lin):
    """Per-group peak, bounding box and roundness of the opened pixels.

    pts: (m, 2) int (u, v) of the opened pixels [px]; g: (m,) their grey levels [DN];
    lab: (m,) group labels (`cluster_points`); background: [DN]; lin: (m,) linear
    indices v * w + u (raster order breaks ties of the peak).
    Returns peak_idx (n_groups,) index into pts of each group's peak; umin, umax,
    vmin, vmax (n_groups,) inclusive bounding box [px]; roundness (n_groups,) of the
    grey-level second moments (1 when undefined); order (m,) the pixels sorted by
    group, brightest first; starts (n_groups,) the first of each group in `order`.
    """
    order = np.lexsort((lin, -g, lab))  # raster order breaks ties
    lab_s = lab[order]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(lab_s)) + 1])
    u = pts[order, 0].astype(np.float64)
    v = pts[order, 1].astype(np.float64)
    wgt = np.maximum(g[order] - background, 0.0)
    peak_idx = order[starts]
    umin = np.minimum.reduceat(u, starts)
    umax = np.maximum.reduceat(u, starts)
    vmin = np.minimum.reduceat(v, starts)
    vmax = np.maximum.reduceat(v, starts)
    s0 = np.add.reduceat(wgt, starts)
    with np.errstate(invalid="ignore", divide="ignore"):
        mu = np.add.reduceat(wgt * u, starts) / s0
        mv = np.add.reduceat(wgt * v, starts) / s0
        uu = np.add.reduceat(wgt * u * u, starts) / s0 - mu * mu
        vv = np.add.reduceat(wgt * v * v, starts) / s0 - mv * mv
        uv = np.add.reduceat(wgt * u * v, starts) / s0 - mu * mv
        half = 0.5 * (uu + vv)
        disc = np.sqrt(np.maximum(0.25 * (uu - vv) ** 2 + uv**2, 0.0))
        roundness = np.where(half + disc > 0, np.sqrt(np.maximum(half - disc, 0) / (half + disc)),
                             1.0)
    return peak_idx, umin, umax, vmin, vmax, roundness, order, starts

