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

Numpy twins (tests/irtrack/detect/test_tile_kernel.py compares each pair):
`fill_window` of centroid.gather_windows on the pasted frame and of object_frame.impute,
`opened` of seeds.opened_mask.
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


# columns of BlobModels.params
MODEL_U = 0  # centroid u [px]
MODEL_V = 1  # centroid v [px]
MODEL_SIGMA = 2  # blob sigma [px]
MODEL_AMPLITUDE = 3  # Gaussian amplitude above background [DN]


class BlobModels(NamedTuple):
    """Gaussian models of the blobs of the last pass, for the pixels of unsent tiles:

        model(u, v) = sum_q A_q exp(-(u - u_q)^2 / 2 s_q^2) exp(-(v - v_q)^2 / 2 s_q^2)

    over the blobs q = near[:n] that can reach a window, each zero beyond +-radius_px
    of its rounded centroid. params (n_blobs, 4) float64 rows (MODEL_U, MODEL_V,
    MODEL_SIGMA, MODEL_AMPLITUDE); near (n_markers,) int64; profiles (2, n_markers, K)
    float64 scratch of the separable factors of near[q] over a window: profiles[0, q] =
    exp(-(u - u_q)^2 / 2 s_q^2) along u, profiles[1, q] = A_q exp(-(v - v_q)^2 / 2 s_q^2)
    along v. (Few arrays: every array a compiled function receives costs a reference
    count update on entry and exit.)
    """

    params: np.ndarray
    radius_px: int
    near: np.ndarray
    profiles: np.ndarray


class CameraPass(NamedTuple):
    """One camera in one centroid pass: its index, levels [DN] (CameraLevels's) and how
    its unsent pixels read: fill_dn, or with use_model background_dn + the models of
    BlobModels.near[:n_models]."""

    camera: int
    fill_dn: float
    background_dn: float
    threshold_dn: float
    saturation_dn: float
    use_model: bool
    n_models: int


class BlobPatch(NamedTuple):
    """The pixels around one blob's peak (u_px, v_px) for one pass: values and signal
    (= values - background) (P, P) float64."""

    u_px: int
    v_px: int
    values: np.ndarray
    signal: np.ndarray


class Window(NamedTuple):
    """A centroid window: values and signal (k, k) float64 scratch for a window that is
    not a slice of the blob's patch; offsets (k,) float64 pixel offsets -r .. r."""

    values: np.ndarray
    signal: np.ndarray
    offsets: np.ndarray


class Masks(NamedTuple):
    """(m, m) bool scratch of a search or check window: bright pixels, their opening."""

    bright: np.ndarray
    opened: np.ndarray


# ---------------------------------------------------------------- pixels


@njit(cache=True, error_model="numpy")
def model_profiles(models, n_models, u0, v0, k):
    """profiles[:, q, j] <- the factors of model near[q] at column u0 + j and row v0 + j,
    j < k (see BlobModels), zero beyond +-radius_px of its rounded centroid."""
    gu = models.profiles[0]
    gv = models.profiles[1]
    for q in range(n_models):
        b = models.near[q]
        cu = models.params[b, MODEL_U]
        cv = models.params[b, MODEL_V]
        s = models.params[b, MODEL_SIGMA]
        a = models.params[b, MODEL_AMPLITUDE]
        ru = np.rint(cu)
        rv = np.rint(cv)
        for j in range(k):
            u = u0 + j
            # gu = exp(-(u - u_q)^2 / 2 s^2)
            gu[q, j] = (math.exp(-0.5 * ((u - cu) / s) ** 2)
                        if abs(u - ru) <= models.radius_px else 0.0)
            v = v0 + j
            # gv = A exp(-(v - v_q)^2 / 2 s^2)
            gv[q, j] = (a * math.exp(-0.5 * ((v - cv) / s) ** 2)
                        if abs(v - rv) <= models.radius_px else 0.0)


@njit(cache=True, error_model="numpy")
def fill_window(out, images, cam, cu, cv, models):
    """out (k, k) <- the pixels of camera cam.camera around (cu, cv); unsent pixels (also
    beyond the sensor) read cam.fill_dn, or with cam.use_model background + the models."""
    k = out.shape[0]
    r = k // 2
    t = images.tile_px
    w = images.sizes_px[cam.camera, 0]
    h = images.sizes_px[cam.camera, 1]
    if cam.use_model:
        model_profiles(models, cam.n_models, cu - r, cv - r, k)
    gu = models.profiles[0]
    gv = models.profiles[1]
    # tile column / pixel within it of each window column: k integer divisions, not k^2
    u0 = cu - r
    tu0 = u0 // t
    ru0 = u0 - tu0 * t
    for i in range(k):
        v = cv - r + i
        row_on = v >= 0 and v < h
        tv = v // t
        rv = v - tv * t
        tu = tu0
        ru = ru0
        for j in range(k):
            u = u0 + j
            idx = -1
            if row_on and u >= 0 and u < w:
                idx = images.lut[cam.camera, tv, tu]
            if idx >= 0:
                out[i, j] = images.tiles[idx, rv, ru]
            elif cam.use_model:
                # background + sum_q gv[q, i] gu[q, j]
                s = 0.0
                for q in range(cam.n_models):
                    s += gv[q, i] * gu[q, j]
                out[i, j] = cam.background_dn + s
            else:
                out[i, j] = cam.fill_dn
            ru += 1
            if ru == t:
                ru = 0
                tu += 1


@njit(cache=True, error_model="numpy")
def read_known(known, unsent, images, cam, pu, pv, models):
    """known (P, P) <- the sent pixels of camera cam.camera around (pu, pv), NaN where not
    sent; unsent (P, P) <- True there."""
    probe = CameraPass(cam.camera, np.nan, 0.0, 0.0, 0.0, False, 0)
    fill_window(known, images, probe, pu, pv, models)
    p = known.shape[0]
    for i in range(p):
        for j in range(p):
            unsent[i, j] = np.isnan(known[i, j])


@njit(cache=True, error_model="numpy")
def patch_pass(blob, known, unsent, cam, models):
    """blob.values (P, P) <- known (P, P) with the unsent (P, P) pixels read as in
    fill_window; blob.signal <- values - background."""
    p = blob.values.shape[0]
    r = p // 2
    if cam.use_model:
        model_profiles(models, cam.n_models, blob.u_px - r, blob.v_px - r, p)
    gu = models.profiles[0]
    gv = models.profiles[1]
    for i in range(p):
        for j in range(p):
            if not unsent[i, j]:
                val = known[i, j]
            elif cam.use_model:
                acc = 0.0
                for q in range(cam.n_models):
                    acc += gv[q, i] * gu[q, j]
                val = cam.background_dn + acc
            else:
                val = cam.fill_dn
            blob.values[i, j] = val
            blob.signal[i, j] = val - cam.background_dn


@njit(cache=True, error_model="numpy")
def window(blob, scratch, images, cam, cu, cv, models):
    """(values, signal) (k, k) of the window centred at (cu, cv): slices of the blob's
    patch when inside it, else read afresh into the scratch (the same pixels)."""
    k = scratch.values.shape[0]
    p = blob.values.shape[0]
    i0 = cv - blob.v_px + p // 2 - k // 2
    j0 = cu - blob.u_px + p // 2 - k // 2
    if i0 >= 0 and j0 >= 0 and i0 + k <= p and j0 + k <= p:
        return blob.values[i0:i0 + k, j0:j0 + k], blob.signal[i0:i0 + k, j0:j0 + k]
    fill_window(scratch.values, images, cam, cu, cv, models)
    for i in range(k):
        for j in range(k):
            scratch.signal[i, j] = scratch.values[i, j] - cam.background_dn
    return scratch.values[:, :], scratch.signal[:, :]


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
