"""Reading object-mode tiles in compiled code: the pixels of a window, unsent ones modelled.

Takes the tiles of every camera of one frame set (`TileImages`: (n_tiles, t, t)
uint8/uint16 pixels, their camera and (u0, v0) origin [px], each camera's sensor size)
and gives float64 windows of grey levels [DN] around integer pixel centres (u, v):

    pixel (u, v) of camera c = tiles[lut[c, v // t, u // t], v % t, u % t]

with `lut` the per-camera tile grid (-1: tile not sent). A pixel of an unsent tile, or
beyond the sensor, reads a fill level (the frame's background, rounded), or, in the
imputation passes, the background plus the Gaussian models of the blobs near it
(`BlobModels`), as irtrack.detect.object_frame.impute fills a mosaic. A window is
(k, k), element [i, j] pixel (u, v) = (cu - k // 2 + j, cv - k // 2 + i).

The functions called once per window or blob take only the arrays they read (a camera's
`CameraPixels`, the models' profiles over the window): every array a compiled function
receives costs an atomic reference count update on entry and on exit, which would
otherwise cost more than the arithmetic.

Numpy twins (tests/irtrack/detect/tiles/test_tile_kernel.py compares each pair):
`fill_window` of centroid.gather_windows on the pasted frame, `patch_pass` with models of
object_frame.impute, `opened` of the dense opening (tests/irtrack/detect/_opening.py).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit


class TileImages(NamedTuple):
    """The pixels of every camera of one frame set, read through the tile grid.

    tiles (n_tiles, t, t) uint8/uint16 of all cameras; lut (n_cams, grid_h, grid_w) int32
    index into tiles of tile (v // t, u // t) of each camera, -1 = not sent; tile_px t;
    sizes_px (n_cams, 2) int64 sensor (width, height).
    """

    tiles: np.ndarray
    lut: np.ndarray
    tile_px: int
    sizes_px: np.ndarray


class CameraPixels(NamedTuple):
    """The pixels of one camera: lut (grid_h, grid_w) int32 its tile grid (-1 = not sent),
    tiles (n_tiles, t, t) of the frame set, tile_px t, sensor width and height [px]."""

    lut: np.ndarray
    tiles: np.ndarray
    tile_px: int
    width_px: int
    height_px: int


@njit(cache=True)
def camera_pixels(images, c):
    """CameraPixels of camera c of a TileImages."""
    return CameraPixels(images.lut[c], images.tiles, images.tile_px, images.sizes_px[c, 0],
                        images.sizes_px[c, 1])


# columns of BlobModels.params
MODEL_U = 0  # centroid u [px]
MODEL_V = 1  # centroid v [px]
MODEL_SIGMA = 2  # blob sigma [px]
MODEL_AMPLITUDE = 3  # Gaussian amplitude above background [DN]


class BlobModels(NamedTuple):
    """Gaussian models of the blobs of the last pass, for the pixels of unsent tiles:

        model(u, v) = sum_q A_q exp(-(u - u_q)^2 / 2 s_q^2) exp(-(v - v_q)^2 / 2 s_q^2)

    over the blobs q that can reach a window, each zero beyond +-radius_px of its rounded
    centroid. params (n_blobs, 4) float64 rows (MODEL_U, MODEL_V, MODEL_SIGMA,
    MODEL_AMPLITUDE); tables (2, n_blobs, 2 radius_px + 1) float64 the two factors of each
    model at the integer offsets d - radius_px from its rounded centroid (`model_tables`):
    tables[0, b, d] = exp(-(u - u_b)^2 / 2 s_b^2) along u, tables[1, b, d] =
    A_b exp(-(v - v_b)^2 / 2 s_b^2) along v.
    """

    params: np.ndarray
    radius_px: int
    tables: np.ndarray


@njit(cache=True)
def new_models(n_blobs, radius_px):
    """BlobModels of n_blobs blobs (sigma 1, the rest 0; tables still to fill)."""
    params = np.zeros((n_blobs, 4))
    params[:, MODEL_SIGMA] = 1.0
    return BlobModels(params, radius_px, np.zeros((2, n_blobs, 2 * radius_px + 1)))


class CameraPass(NamedTuple):
    """One camera in one centroid pass: its index, levels [DN] (CameraLevels's) and how
    its unsent pixels read: fill_dn, or with use_model background_dn + the n_models
    models whose profiles over the patch were given."""

    camera: int
    fill_dn: float
    background_dn: float
    threshold_dn: float
    saturation_dn: float
    use_model: bool
    n_models: int


# ---------------------------------------------------------------- pixels


@njit(cache=True, error_model="numpy")
def model_tables(models, on):
    """tables[:, b] <- the two factors of model b at its rounded centroid +- radius_px, for
    every b with on[b] (see BlobModels)."""
    rad = models.radius_px
    params = models.params
    tables = models.tables
    for b in range(on.shape[0]):
        if not on[b]:
            continue
        cu = params[b, MODEL_U]
        cv = params[b, MODEL_V]
        s = params[b, MODEL_SIGMA]
        a = params[b, MODEL_AMPLITUDE]
        u0 = int(np.rint(cu)) - rad
        v0 = int(np.rint(cv)) - rad
        for d in range(2 * rad + 1):
            # exp(-(u - u_b)^2 / 2 s^2) and A exp(-(v - v_b)^2 / 2 s^2)
            tables[0, b, d] = math.exp(-0.5 * ((u0 + d - cu) / s) ** 2)
            tables[1, b, d] = a * math.exp(-0.5 * ((v0 + d - cv) / s) ** 2)


@njit(cache=True, error_model="numpy")
def model_profiles(profiles, models, near, n_models, u0, v0, k):
    """profiles (2, >= n_models, >= k) <- the factors of models near[:n_models] at columns
    u0 + j ([0, q, j]) and rows v0 + j ([1, q, j]), j < k (read from their tables), zero
    beyond +-radius_px of each rounded centroid."""
    tu = models.tables[0]
    tv = models.tables[1]
    params = models.params
    rad = models.radius_px
    span = 2 * rad
    for q in range(n_models):
        b = near[q]
        du = u0 - (int(np.rint(params[b, MODEL_U])) - rad)
        dv = v0 - (int(np.rint(params[b, MODEL_V])) - rad)
        for j in range(k):
            d = du + j
            profiles[0, q, j] = tu[b, d] if d >= 0 and d <= span else 0.0
            d = dv + j
            profiles[1, q, j] = tv[b, d] if d >= 0 and d <= span else 0.0


@njit(cache=True, error_model="numpy")
def fill_window(out, pixels, cu, cv, fill_dn):
    """out (k, k) <- the pixels of a camera (CameraPixels) around (cu, cv); unsent pixels
    (also beyond the sensor) read fill_dn. Each row is read in runs of one tile."""
    k = out.shape[0]
    r = k // 2
    t = pixels.tile_px
    w = pixels.width_px
    h = pixels.height_px
    lut = pixels.lut
    tiles = pixels.tiles
    for i in range(k):
        v = cv - r + i
        if v < 0 or v >= h:
            for j in range(k):
                out[i, j] = fill_dn
            continue
        tv = v // t
        rv = v - tv * t
        j = 0
        u = cu - r
        while j < k:
            if u < 0 or u >= w:
                out[i, j] = fill_dn
                j += 1
                u += 1
                continue
            tu = u // t
            ru = u - tu * t
            run = min(t - ru, k - j, w - u)  # the pixels of this row in tile (tv, tu)
            idx = lut[tv, tu]
            if idx >= 0:
                for q in range(run):
                    out[i, j + q] = tiles[idx, rv, ru + q]
            else:
                for q in range(run):
                    out[i, j + q] = fill_dn
            j += run
            u += run


@njit(cache=True, error_model="numpy")
def read_known(known, unsent, pixels, pu, pv):
    """known (P, P) <- the sent pixels of a camera (CameraPixels) around (pu, pv), NaN where
    not sent; unsent (P, P) <- True there."""
    fill_window(known, pixels, pu, pv, np.nan)
    p = known.shape[0]
    for i in range(p):
        for j in range(p):
            unsent[i, j] = np.isnan(known[i, j])


@njit(cache=True, error_model="numpy")
def patch_pass(values, signal, known, unsent, cam, profiles):
    """values (P, P) <- known (P, P) with the unsent (P, P) pixels read as cam.fill_dn, or
    with cam.use_model as background + sum_q profiles[1, q, i] profiles[0, q, j] over the
    cam.n_models models (their profiles over this patch); signal <- values - background."""
    p = values.shape[0]
    gu = profiles[0]
    gv = profiles[1]
    fill = cam.fill_dn
    background = cam.background_dn
    use_model = cam.use_model
    n_models = cam.n_models
    for i in range(p):
        for j in range(p):
            if not unsent[i, j]:
                val = known[i, j]
            elif use_model:
                acc = 0.0
                for q in range(n_models):
                    acc += gv[q, i] * gu[q, j]
                val = background + acc
            else:
                val = fill
            values[i, j] = val
            signal[i, j] = val - background


@njit(cache=True, error_model="numpy")
def is_opened(pixels, threshold_dn, u, v):
    """Whether pixel (u, v) of a camera (CameraPixels) survives the 2 x 2 opening of its
    bright pixels (sent, on the sensor and > threshold_dn): it and the three others of a
    2 x 2 block holding it are bright (seeds.bright_points's test, one pixel)."""
    lut = pixels.lut
    tiles = pixels.tiles
    t = pixels.tile_px
    w = pixels.width_px
    h = pixels.height_px
    mask = 0  # bit 3 i + j: pixel (u - 1 + j, v - 1 + i) is bright
    for i in range(3):
        y = v - 1 + i
        if y < 0 or y >= h:
            continue
        for j in range(3):
            x = u - 1 + j
            if x < 0 or x >= w:
                continue
            idx = lut[y // t, x // t]
            if idx >= 0 and tiles[idx, y % t, x % t] > threshold_dn:
                mask |= 1 << (3 * i + j)
    # the four 2 x 2 blocks holding the centre (bit 4): bits 0 1 3 4, 1 2 4 5, 3 4 6 7, 4 5 7 8
    return ((mask & 27) == 27 or (mask & 54) == 54 or (mask & 216) == 216
            or (mask & 432) == 432)


@njit(cache=True, error_model="numpy")
def opened(bright, out):
    """out (k, k) <- the 2 x 2 opening of the bool mask bright (k, k): the union of its
    all-bright 2 x 2 blocks."""
    k = bright.shape[0]
    out[:, :] = False
    for i in range(k - 1):
        for j in range(k - 1):
            if bright[i, j] and bright[i + 1, j] and bright[i, j + 1] and bright[i + 1, j + 1]:
                out[i, j] = True
                out[i + 1, j] = True
                out[i, j + 1] = True
                out[i + 1, j + 1] = True


@njit(cache=True, error_model="numpy")
def bright_rows(values, threshold_dn, rows):
    """rows[0, i] <- the bright pixels (> threshold_dn) of row i of values (k, k) as bits
    (bit j = column j), rows[1, i] <- their 2 x 2 opening (`opened_rows`)."""
    k = values.shape[0]
    for i in range(k):
        bits = 0
        for j in range(k):
            if values[i, j] > threshold_dn:
                bits |= 1 << j
        rows[0, i] = bits
    opened_rows(rows, k)


@njit(cache=True, error_model="numpy")
def brightest_opened(values, rows):
    """The brightest pixel of values (k, k) among the opened ones of rows[1] (`bright_rows`),
    first in raster order on ties -> (value, row, column); value -1 when none is opened."""
    k = values.shape[0]
    best = -1.0
    bi = 0
    bj = 0
    for i in range(k):
        bits = rows[1, i]
        for j in range(k):
            if bits >> j & 1 and values[i, j] > best:
                best = values[i, j]
                bi = i
                bj = j
    return best, bi, bj


@njit(cache=True, error_model="numpy")
def opened_rows(rows, k):
    """rows (2, >= k) int64: rows[0, i] the bright mask of row i (bit j = column j, k <= 62)
    -> rows[1, i] <- the 2 x 2 opening (`opened`) of that row, as bits: a block of rows i,
    i + 1 and columns j, j + 1 is all bright where b_i & (b_i >> 1) & b_{i+1} & (b_{i+1} >> 1)
    has bit j, and opens those four pixels."""
    prev = 0  # the blocks of rows i - 1, i
    for i in range(k):
        blocks = 0
        if i + 1 < k:
            a, b = rows[0, i], rows[0, i + 1]
            blocks = a & (a >> 1) & b & (b >> 1)
        rows[1, i] = prev | (prev << 1) | blocks | (blocks << 1)
        prev = blocks
