"""The full search of object-mode frames in compiled code: every LED blob in the tiles.

Takes a frame set's tiles (irtrack.detect.tiles.tile_set.TileSet), the cameras to search and
their `Levels` [DN]; gives each camera's `Detections` in sensor pixels (u, v) [px], those
of irtrack.detect.object_frame.detect_object_frame (its numpy twin; the tests compare
them), with the stages of irtrack.detect.full_frame:

1. opened bright pixels: value > threshold inside a 2 x 2 block of bright pixels
   (seeds.bright_points's opening; unsent pixels and pixels beyond the sensor are dark);
2. groups: 8-connected cells of cluster_cell_px px on the sensor grid (seeds.cluster_points
   on detect_object_frame's mosaic, whose grid is the sensor's);
3. per group its peak (brightest opened pixel, first in raster order on ties), bounding
   box and grey-level roundness (seeds.group_stats); a group within +-window_radius_px of
   its peak and round is a simple blob, any other goes to irtrack.detect.merged
   (resolve_group, in numpy, on a crop pasted from its tiles: rare);
4. the centroids of the simple blobs with the imputation of unsent pixels, all cameras in
   one compiled call (irtrack.detect.tiles.tile_kernel.measure_blobs).

Stages 1-3 are one compiled call (`find_groups`) and stage 4 another (`measure_peaks`):
a few hundred microseconds per camera where the mosaic search takes milliseconds, so the
tracker can search a camera whenever it needs to without a late frame set.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from irtrack.detect.levels import DetectorConfig, Levels
from irtrack.detect.merged import resolve_group
from irtrack.detect.object_frame import IMPUTE_EXTRA_PX
from irtrack.detect.seeds import Group, with_extra
from irtrack.detect.tiles.tile_centroid import (
    COL_AREA,
    COL_OK,
    COL_PEAK,
    COL_ROUNDNESS,
    COL_SATURATED,
    COL_U,
    COL_V,
    N_COLUMNS,
)
from irtrack.detect.tiles.tile_kernel import (
    CameraLevels,
    PatchScratch,
    WindowResults,
    camera_levels,
    kernel_settings,
)
from irtrack.detect.tiles.tile_measure import N_PRIOR_COLUMNS, measure_blobs
from irtrack.detect.tiles.tile_pixels import camera_pixels, is_opened, new_models, read_known
from irtrack.detect.tiles.tile_set import TileSet
from irtrack.records.detections import FLAG_EDGE, FLAG_SATURATED, Detections
from irtrack.records.errors import FrameError

# columns of find_groups' group rows (float64)
GROUP_CAMERA = 0
GROUP_PEAK_U = 1  # peak pixel (u, v) [px]
GROUP_PEAK_V = 2
GROUP_U_MIN = 3  # inclusive bounding box of the opened pixels [px]
GROUP_V_MIN = 4
GROUP_U_MAX = 5
GROUP_V_MAX = 6
GROUP_ROUNDNESS = 7  # sqrt(minor / major) of the grey-level second moments, 1 if undefined
GROUP_SIMPLE = 8  # 1: within +-window_radius_px of its peak and round, else 0
GROUP_FIRST = 9  # its opened pixels are pixels[first : first + count]
GROUP_COUNT = 10
N_GROUP_COLUMNS = 11


@njit(cache=True, error_model="numpy")
def _find(parent, k):
    """Root of k in the union-find forest `parent`, with path halving."""
    while parent[k] != k:
        parent[k] = parent[parent[k]]
        k = parent[k]
    return k


@njit(cache=True, error_model="numpy")
def camera_groups(images, origins_px, c, lo, hi, threshold_dn, background_dn, cell_px,
                  radius_px, merge_roundness, cells, work, pixels, values, groups, n_pix,
                  n_groups):
    """Stages 1-3 for camera c (its tiles lo .. hi - 1, origins_px (n_tiles, 2) int64):
    appends its opened pixels to pixels (cap, 3) int64 rows (u, v, group) and values (cap,)
    float64 from row n_pix on, sorted by group, and its groups to groups (cap,
    N_GROUP_COLUMNS) from row n_groups on -> (n_pix, n_groups) after. cells (grid_h,
    grid_w) int32 scratch of the cell grid, all -1 (left so); work (cap, 3) int64 scratch."""
    cam_pixels = camera_pixels(images, c)
    tiles = images.tiles
    t = images.tile_px
    w, h = images.sizes_px[c, 0], images.sizes_px[c, 1]
    # 1. opened bright pixels (u, v, value) into work / values, in tile order
    n = 0
    for b in range(lo, hi):
        u0, v0 = origins_px[b, 0], origins_px[b, 1]
        for i in range(t):
            v = v0 + i
            for j in range(t):
                u = u0 + j
                if u < w and v < h and tiles[b, i, j] > threshold_dn \
                        and is_opened(cam_pixels, threshold_dn, u, v):
                    work[n, 0] = u
                    work[n, 1] = v
                    values[n_pix + n] = tiles[b, i, j]
                    n += 1
    if n == 0:
        return n_pix, n_groups
    # 2. cells of cell_px on the sensor grid, 8-connected ones joined (union-find)
    cell_of = np.empty(n, np.int64)
    cell_uv = np.empty((n, 2), np.int64)
    parent = np.empty(n, np.int64)
    n_cells = 0
    for k in range(n):
        cu, cv = work[k, 0] // cell_px, work[k, 1] // cell_px
        if cells[cv, cu] < 0:
            cells[cv, cu] = n_cells
            cell_uv[n_cells, 0] = cu
            cell_uv[n_cells, 1] = cv
            parent[n_cells] = n_cells
            n_cells += 1
        cell_of[k] = cells[cv, cu]
    gh, gw = cells.shape[0], cells.shape[1]
    for k in range(n_cells):
        cu, cv = cell_uv[k, 0], cell_uv[k, 1]
        for du, dv in ((1, 0), (-1, 1), (0, 1), (1, 1)):
            nu, nv = cu + du, cv + dv
            if nu < 0 or nu >= gw or nv >= gh or cells[nv, nu] < 0:
                continue
            a, b2 = _find(parent, k), _find(parent, cells[nv, nu])
            if a != b2:
                parent[max(a, b2)] = min(a, b2)
    for k in range(n_cells):
        cells[cell_uv[k, 1], cell_uv[k, 0]] = -1
    # groups numbered in the order of their first cell
    group_of_root = np.full(n_cells, -1, np.int64)
    n_new = 0
    for k in range(n_cells):
        root = _find(parent, k)
        if group_of_root[root] < 0:
            group_of_root[root] = n_new
            n_new += 1
    # 3. peak (brightest, first in raster order on ties), bounding box, pixel counts
    g0 = n_groups
    for q in range(n_new):
        row = groups[g0 + q]
        row[GROUP_CAMERA] = c
        row[GROUP_PEAK_U] = -1.0
        row[GROUP_COUNT] = 0.0
    best = np.full(n_new, -np.inf)
    group_of = np.empty(n, np.int64)
    for k in range(n):
        q = group_of_root[_find(parent, cell_of[k])]
        group_of[k] = q
        row = groups[g0 + q]
        u, v, val = work[k, 0], work[k, 1], values[n_pix + k]
        if row[GROUP_COUNT] == 0:
            row[GROUP_U_MIN] = u
            row[GROUP_U_MAX] = u
            row[GROUP_V_MIN] = v
            row[GROUP_V_MAX] = v
        row[GROUP_U_MIN] = min(row[GROUP_U_MIN], u)
        row[GROUP_U_MAX] = max(row[GROUP_U_MAX], u)
        row[GROUP_V_MIN] = min(row[GROUP_V_MIN], v)
        row[GROUP_V_MAX] = max(row[GROUP_V_MAX], v)
        row[GROUP_COUNT] += 1.0
        if val > best[q] or (val == best[q] and (v < row[GROUP_PEAK_V] or (
                v == row[GROUP_PEAK_V] and u < row[GROUP_PEAK_U]))):
            best[q] = val
            row[GROUP_PEAK_U] = u
            row[GROUP_PEAK_V] = v
    # pixels sorted by group (counting sort), tile order within a group
    first = n_pix
    for q in range(n_new):
        groups[g0 + q, GROUP_FIRST] = first
        first += int(groups[g0 + q, GROUP_COUNT])
    fill = np.zeros(n_new, np.int64)
    order_values = values[n_pix:n_pix + n].copy()
    for k in range(n):
        q = group_of[k]
        dst = int(groups[g0 + q, GROUP_FIRST]) + fill[q]
        fill[q] += 1
        pixels[dst, 0] = work[k, 0]
        pixels[dst, 1] = work[k, 1]
        pixels[dst, 2] = g0 + q
        values[dst] = order_values[k]
    # grey-level roundness: second moments of max(I - background, 0) about the mean,
    # in pixels relative to the peak (small numbers: no cancellation)
    for q in range(n_new):
        row = groups[g0 + q]
        a = int(row[GROUP_FIRST])
        pu, pv = row[GROUP_PEAK_U], row[GROUP_PEAK_V]
        s0 = 0.0
        su = 0.0
        sv = 0.0
        suu = 0.0
        svv = 0.0
        suv = 0.0
        for k in range(a, a + int(row[GROUP_COUNT])):
            wgt = max(values[k] - background_dn, 0.0)
            du = pixels[k, 0] - pu
            dv = pixels[k, 1] - pv
            s0 += wgt
            su += wgt * du
            sv += wgt * dv
            suu += wgt * du * du
            svv += wgt * dv * dv
            suv += wgt * du * dv
        roundness = 1.0
        if s0 > 0:
            mu, mv = su / s0, sv / s0
            uu = suu / s0 - mu * mu
            vv = svv / s0 - mv * mv
            uv = suv / s0 - mu * mv
            half = 0.5 * (uu + vv)
            disc = np.sqrt(max(0.25 * (uu - vv) ** 2 + uv * uv, 0.0))
            if half + disc > 0:
                roundness = np.sqrt(max(half - disc, 0.0) / (half + disc))
        row[GROUP_ROUNDNESS] = roundness
        simple = (row[GROUP_U_MIN] >= pu - radius_px and row[GROUP_U_MAX] <= pu + radius_px
                  and row[GROUP_V_MIN] >= pv - radius_px
                  and row[GROUP_V_MAX] <= pv + radius_px and roundness >= merge_roundness)
        row[GROUP_SIMPLE] = 1.0 if simple else 0.0
    return n_pix + n, n_groups + n_new


@njit(cache=True, error_model="numpy")
def find_groups(images, tile_cam, origins_px, bounds, levels, search, cell_px, radius_px,
                merge_roundness, cells, pixels, values, groups):
    """Stages 1-3 for the cameras with search[c] (camera_groups) -> (n_pix, n_groups);
    images' lut all -1, filled from tile_cam / origins_px here and reset on return."""
    t = images.tile_px
    for b in range(images.tiles.shape[0]):
        images.lut[tile_cam[b], origins_px[b, 1] // t, origins_px[b, 0] // t] = b
    work = np.empty((pixels.shape[0], 2), np.int64)
    n_pix = 0
    n_groups = 0
    for c in range(bounds.shape[0] - 1):
        if search[c]:
            n_pix, n_groups = camera_groups(
                images, origins_px, c, bounds[c], bounds[c + 1], levels.threshold_dn[c],
                levels.background_dn[c], cell_px, radius_px, merge_roundness, cells, work,
                pixels, values, groups, n_pix, n_groups)
    for b in range(images.tiles.shape[0]):
        images.lut[tile_cam[b], origins_px[b, 1] // t, origins_px[b, 0] // t] = -1
    return n_pix, n_groups


@njit(cache=True, error_model="numpy")
def measure_peaks(images, tile_cam, origins_px, levels, peaks_px, valid, settings, results,
                  patches):
    """Stage 4: the centroids of the blobs at peaks_px (n_cams, n_slots, 2) int64 where
    valid (n_cams, n_slots), imputation passes included, into results.columns (WindowResults
    of (n_cams, n_slots)); images' lut filled and reset as in find_groups."""
    t = images.tile_px
    for b in range(images.tiles.shape[0]):
        images.lut[tile_cam[b], origins_px[b, 1] // t, origins_px[b, 0] // t] = b
    n_cams, n_slots = valid.shape[0], valid.shape[1]
    n = n_cams * n_slots
    good = np.zeros(n, np.bool_)
    peaks = np.zeros((n, 2), np.int64)
    for c in range(n_cams):
        pixels = camera_pixels(images, c)
        for m in range(n_slots):
            if valid[c, m]:
                g = c * n_slots + m
                good[g] = True
                peaks[g, 0] = peaks_px[c, m, 0]
                peaks[g, 1] = peaks_px[c, m, 1]
                read_known(patches.known[g], patches.unsent[g], pixels, peaks[g, 0],
                           peaks[g, 1])
    models = new_models(n, settings.window_radius_px + IMPUTE_EXTRA_PX)
    measure_blobs(images, levels, settings, results, patches, good, peaks, models,
                  np.full((n, N_PRIOR_COLUMNS), np.nan))
    for b in range(images.tiles.shape[0]):
        images.lut[tile_cam[b], origins_px[b, 1] // t, origins_px[b, 0] // t] = -1


_CELLS: dict[tuple[int, int], np.ndarray] = {}


def _cells(grid_h: int, grid_w: int) -> np.ndarray:
    """The reused (grid_h, grid_w) int32 cell grid, all -1 between calls."""
    key = (grid_h, grid_w)
    if key not in _CELLS:
        _CELLS[key] = np.full(key, -1, np.int32)
    return _CELLS[key]


def search_object_frames(ts: TileSet, cameras: Sequence[int], levels: Sequence[Levels],
                         config: DetectorConfig | None = None) -> dict[int, Detections]:
    """The full search of the given cameras of a tile set -> {camera index: Detections}.

    Args:
        ts: the frame set's tiles (irtrack.detect.tiles.tile_set.tile_set).
        cameras: indices of the cameras to search.
        levels: per camera of the set its Levels (those of `cameras` are used).
        config: detector settings (tile_px must be a multiple of cluster_cell_px, so
            that the cell grid is detect_object_frame's).
    Raises FrameError as detect_object_frame: a background at or above the threshold,
    or more than config.max_blobs blobs in a camera.
    """
    cfg = config or DetectorConfig()
    t = ts.images.tile_px
    cell = cfg.cluster_cell_px
    if t % cell:
        raise FrameError(f"search_object_frames: tiles of {t} px are not a multiple of"
                         f" DetectorConfig.cluster_cell_px = {cell}; use detect_object_frame")
    search = np.zeros(ts.n_cams, bool)
    search[list(cameras)] = True
    for c in cameras:
        if ts.fill_dn[c] > levels[c].threshold_dn:
            raise FrameError(f"camera '{ts.frames[c].camera}': the background of its unsent"
                             f" pixels ({ts.fill_dn[c]:.0f} DN) is above the threshold"
                             f" {levels[c].threshold_dn:.1f} DN; lower the exposure or set"
                             " DetectorConfig.threshold_dn")
    lv = camera_levels(ts, [levels[c] if search[c] else None for c in range(ts.n_cams)])
    n_search = int(sum(ts.bounds[c + 1] - ts.bounds[c] for c in cameras))
    cap = max(n_search * t * t, 1)
    sizes = ts.images.sizes_px
    cells = _cells(int(-(-sizes[:, 1].max() // cell)), int(-(-sizes[:, 0].max() // cell)))
    pixels = np.empty((cap, 3), np.int64)
    values = np.empty(cap)
    groups = np.empty((cap, N_GROUP_COLUMNS))
    n_pix, n_groups = find_groups(ts.images, ts.tile_cam, ts.origins_px, ts.bounds, lv, search,
                                  cell, cfg.window_radius_px, float(cfg.merge_roundness),
                                  cells, pixels, values, groups)
    groups = groups[:n_groups]
    cam_of = groups[:, GROUP_CAMERA].astype(np.int64)
    counts = np.bincount(cam_of, minlength=ts.n_cams)
    for c in cameras:
        if counts[c] > cfg.max_blobs:
            raise FrameError(f"camera '{ts.frames[c].camera}': {counts[c]} blobs (limit"
                             f" DetectorConfig.max_blobs = {cfg.max_blobs}): noise or a wrong"
                             " threshold; raise threshold_dn / threshold_sigma")
    peaks = {c: [] for c in cameras}
    extra = {c: [] for c in cameras}
    for row in groups:
        c = int(row[GROUP_CAMERA])
        if row[GROUP_SIMPLE] > 0:
            peaks[c].append((int(row[GROUP_PEAK_U]), int(row[GROUP_PEAK_V])))
            continue
        group = _resolve(ts, c, levels[c], cfg, row, pixels)  # merged or large: rare
        peaks[c].extend((int(u), int(v)) for u, v in
                        (np.concatenate(group.peaks) if group.peaks else np.zeros((0, 2))))
        extra[c].extend(group.extra)
    n_slots = max((len(p) for p in peaks.values()), default=0)
    blobs = _measure(ts, lv, cfg, peaks, n_slots) if n_slots else None
    out = {}
    for c in cameras:
        out[c] = _detections(ts.frames[c], blobs[c, :len(peaks[c])] if blobs is not None
                             else np.zeros((0, N_COLUMNS)), extra[c], cfg)
    return out


def _measure(ts: TileSet, lv: CameraLevels, cfg: DetectorConfig, peaks: dict,
             n_slots: int) -> np.ndarray:
    """(n_cams, n_slots, N_COLUMNS) centroid columns of the peaks of each camera."""
    peaks_px = np.zeros((ts.n_cams, n_slots, 2), np.int64)
    valid = np.zeros((ts.n_cams, n_slots), bool)
    for c, p in peaks.items():
        if p:
            peaks_px[c, :len(p)] = p
            valid[c, :len(p)] = True
    results = WindowResults(np.full((ts.n_cams, n_slots, N_COLUMNS), np.nan),
                            np.zeros((ts.n_cams, n_slots), np.int8),
                            np.full((ts.n_cams, n_slots, 2), np.nan),
                            np.zeros((ts.n_cams, n_slots), bool))
    size = 2 * (cfg.window_radius_px + 2) + 1
    patches = PatchScratch(np.empty((ts.n_cams * n_slots, size, size)),
                           np.empty((ts.n_cams * n_slots, size, size), bool))
    measure_peaks(ts.images, ts.tile_cam, ts.origins_px, lv, peaks_px, valid,
                  kernel_settings(cfg), results, patches)
    return results.columns


def _detections(frame, columns: np.ndarray, extra: list, cfg: DetectorConfig) -> Detections:
    """Detections of one camera: its valid centroids and the merged path's observations,
    FLAG_EDGE within 3 window sigmas of the border, sorted by v then u
    (detect_object_frame's)."""
    ok = columns[:, COL_OK] > 0
    col = columns[ok]
    uv = col[:, COL_U:COL_V + 1]
    area, peak, rnd = col[:, COL_AREA], col[:, COL_PEAK], col[:, COL_ROUNDNESS]
    flags = np.where(col[:, COL_SATURATED] > 0, FLAG_SATURATED, 0).astype(np.uint8)
    uv, area, peak, rnd, flags = with_extra(extra, uv, area, peak, rnd, flags)
    if len(uv) == 0:
        return Detections.empty(frame.camera)
    w, h = frame.size_px
    e3 = 3 * cfg.window_sigma_px
    edge = (uv[:, 0] < e3) | (uv[:, 1] < e3) | (uv[:, 0] > w - 1 - e3) | (uv[:, 1] > h - 1 - e3)
    flags = np.where(edge, flags | FLAG_EDGE, flags & ~np.uint8(FLAG_EDGE)).astype(np.uint8)
    order = np.lexsort((uv[:, 0], uv[:, 1]))
    return Detections(frame.camera, uv[order], area[order], peak[order], rnd[order],
                      flags[order])


def _resolve(ts: TileSet, c: int, levels: Levels, cfg: DetectorConfig, row: np.ndarray,
             pixels: np.ndarray) -> Group:
    """irtrack.detect.merged.resolve_group of one group on a crop of its camera: the tiles
    of its tile group (8-connected sent tiles) on the background, as detect_object_frame's
    mosaic shows it, with the crop's margin beyond the sensor as background too."""
    frame = ts.frames[c]
    t = frame.tile_px
    a, n = int(row[GROUP_FIRST]), int(row[GROUP_COUNT])
    members = pixels[a:a + n, :2].astype(np.int64)
    m = cfg.window_radius_px + 2
    u0, v0 = int(row[GROUP_U_MIN]) - m, int(row[GROUP_V_MIN]) - m
    u1, v1 = int(row[GROUP_U_MAX]) + m, int(row[GROUP_V_MAX]) + m
    crop = np.full((v1 - v0 + 1, u1 - u0 + 1), round(frame.background_dn), frame.tiles.dtype)
    cell = (frame.origins_px // t).astype(np.int64)
    own = _tile_group(cell, tuple(members[0] // t))
    w, h = frame.size_px
    for (tu0, tv0), tile in zip(frame.origins_px[own], frame.tiles[own], strict=True):
        for i in range(t):
            v = tv0 + i
            if v < v0 or v > v1 or v >= h:
                continue
            cols = np.arange(tu0, tu0 + t)
            keep = (cols >= u0) & (cols <= u1) & (cols < w)
            crop[v - v0, cols[keep] - u0] = tile[i, keep]
    group = Group([], [])
    resolve_group(crop, levels, cfg, (m, m, u1 - u0 - m, v1 - v0 - m),
                  members - [u0, v0], group)
    group.peaks = [p + [u0, v0] for p in group.peaks]
    group.extra = [((obs[0][0] + u0, obs[0][1] + v0),) + tuple(obs[1:]) for obs in group.extra]
    return group


def _tile_group(cell: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """(n,) bool: the tiles (cell (n, 2) their grid (column, row)) 8-connected to `start`."""
    index = {tuple(x): k for k, x in enumerate(cell.tolist())}
    own = np.zeros(len(cell), bool)
    todo = [start]
    while todo:
        cu, cv = todo.pop()
        k = index.get((cu, cv))
        if k is None or own[k]:
            continue
        own[k] = True
        todo.extend((cu + du, cv + dv) for du in (-1, 0, 1) for dv in (-1, 0, 1))
    return own
