"""The centroid of one blob in compiled code, on the pixels of object-mode tiles.

Takes one blob's (P, P) patch of pixels centred on its integer peak pixel (u, v) [px]
(grey levels and signal = grey levels - background [DN]) and its camera's levels; gives
its result row (N_COLUMNS,) float64 with the columns COL_* below: the subpixel centroid
[px], area [px], peak above background [DN], roundness, saturation, validity, the blob's
sigma [px] and amplitude [DN].

Each kernel follows a vectorised numpy function of irtrack.detect.centroid step for
step, with the same formulas; the kernels sum in loops where numpy uses matrix
products (newton_centroid, free to reorder its sums, in the order the compiler finds
fastest), so the pairs agree to rounding (tests/irtrack/detect/tiles/test_tile_kernel.py):

    newton_centroid  centroid.newton_centroid   Gaussian-windowed Newton centroid
    blob_sigma       centroid.blob_sigma        blob sigma from the weighted variance
    bright_moments   centroid.window_moments    area, peak, roundness of a window
    blob_centroid    centroid.centroid_windows  the whole centroid of one blob

Windows are (k, k) blocks of the patch, k = 2 r + 1, r = window_radius_px, read in place
(no copies, no array views: each costs atomic reference counting); element [i, j] of a
window is at offset (j - r, i - r) [px] from its centre.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# columns of a blob's result row (blob_centroid's `out`, WindowResults.columns)
COL_U = 0  # centroid u [px]
COL_V = 1  # centroid v [px]
COL_AREA = 2  # bright pixels (> threshold) in the final window [px]
COL_PEAK = 3  # brightest pixel of the final window above background [DN]
COL_ROUNDNESS = 4  # sqrt(minor / major eigenvalue) of the bright pixels' second moments
COL_SATURATED = 5  # 1: a bright pixel at or above saturation, else 0
COL_OK = 6  # 1: a valid centroid (finite, flux > 0, within the window), else 0
COL_SIGMA = 7  # blob sigma seen by the windowed centroid [px]
COL_AMPLITUDE = 8  # amplitude of the Gaussian blob with that weighted flux [DN]
COL_EDGE = 9  # 1: the centroid within edge_px of the sensor border, else 0
COL_IN_PATCH = 10  # 1: every window of the centroid was a slice of the blob's patch
COL_FIRST_U = 11  # first moment of the sent bright pixels of the window at the peak [px]
COL_FIRST_V = 12
N_COLUMNS = 13


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})
def newton_centroid(signal, i0, j0, k, x, y, sigma_w, n_iterations, gain, scratch):
    """Gaussian-windowed centroid of the (k, k) window signal[i0:i0 + k, j0:j0 + k],
    iterated n_iterations times.

    signal: background-subtracted grey levels [DN]; window offsets o_j = j - k // 2 [px];
    (x, y) start [px, window frame]; sigma_w weight sigma [px]; gain: Newton gain, < 0 =
    from the weighted variance at each step; scratch (4, k) float64.
    Returns x, y [px, window frame], the weighted flux sum(w I) and variance v [px^2].
    """
    o0 = float(-(k // 2))  # offset of the first row / column [px]
    # a = 1 / (2 sigma_w^2)
    inv2s2 = 0.5 / sigma_w**2
    flux = 0.0
    var = 0.0
    wu = scratch[0]
    wv = scratch[1]
    pu = scratch[2]
    pv = scratch[3]
    ratio2 = math.exp(-2.0 * inv2s2)
    for _ in range(n_iterations):
        # weights w[j] = exp(-a o_j^2), o_j = j - k // 2 - x, by the recurrence
        # w[j+1] = w[j] q[j], q[0] = exp(-a (2 o_0 + 1)), q[j+1] = q[j] exp(-2a)
        ou = o0 - x
        ov = o0 - y
        wu[0] = math.exp(-inv2s2 * (ou * ou))
        wv[0] = math.exp(-inv2s2 * (ov * ov))
        qu = math.exp(-inv2s2 * (2.0 * ou + 1.0))
        qv = math.exp(-inv2s2 * (2.0 * ov + 1.0))
        for j in range(1, k):
            wu[j] = wu[j - 1] * qu
            wv[j] = wv[j - 1] * qv
            qu *= ratio2
            qv *= ratio2
        # profiles: pu[j] = sum_i wv[i] I[i, j] (along u), pv[i] = sum_j I[i, j] wu[j]
        pu[:] = 0.0
        for i in range(k):
            acc = 0.0
            wvi = wv[i]
            for j in range(k):
                sij = signal[i0 + i, j0 + j]
                pu[j] += wvi * sij
                acc += sij * wu[j]
            pv[i] = acc
        # flux = sum w I; su = sum w I o_u, suu = sum w I o_u^2 (and along v)
        flux = 0.0
        su = 0.0
        sv = 0.0
        suu = 0.0
        svv = 0.0
        for j in range(k):
            a = wu[j] * pu[j]
            ou = (o0 + j) - x
            flux += a
            su += a * ou
            suu += a * ou * ou
            b = wv[j] * pv[j]
            ov = (o0 + j) - y
            sv += b * ov
            svv += b * ov * ov
        # m = sum(w I o) / sum(w I)
        mu = su / flux
        mv = sv / flux
        if gain < 0:
            # v = (sum(w I |o|^2) / sum(w I) - |m|^2) / 2; gain = 1 / (1 - v / sigma_w^2)
            # in [1, 4] (1 where undefined)
            var = 0.5 * ((suu + svv) / flux - (mu * mu + mv * mv))
            step = 1.0 / (1.0 - var * 2.0 * inv2s2)
            if np.isfinite(step):
                step = min(max(step, 1.0), 4.0)
            else:
                step = 1.0
        else:
            step = gain
        # (x, y) <- (x, y) + gain m
        x = x + step * mu
        y = y + step * mv
    return x, y, flux, var


@njit(cache=True, error_model="numpy")
def blob_sigma(var, sigma_w):
    """Blob sigma [px] from the Gaussian-weighted variance var [px^2] of a weight of
    sigma sigma_w [px], in [0.5, 3] (sigma_w where var is not usable)."""
    # s^2 = v sigma_w^2 / (sigma_w^2 - v)
    s2 = var * sigma_w**2 / (sigma_w**2 - var)
    if not (s2 > 0 and np.isfinite(s2)):
        s2 = sigma_w**2
    return min(max(math.sqrt(s2), 0.5), 3.0)


@njit(cache=True, error_model="numpy")
def bright_moments(values, signal, i0, j0, k, threshold_dn, saturation_dn):
    """Area [px], brightest value [DN], saturated (1 / 0) and roundness of the bright
    pixels (values > threshold_dn) of the (k, k) window values[i0:i0 + k, j0:j0 + k],
    moments weighted by max(signal, 0) at the offsets (j - k // 2, i - k // 2) [px]."""
    o0 = float(-(k // 2))
    area = 0.0
    peak = -np.inf
    saturated = 0.0
    tot = 0.0
    m1u = 0.0
    m1v = 0.0
    m2u = 0.0
    m2v = 0.0
    cross = 0.0
    for i in range(k):
        oi = o0 + i
        for j in range(k):
            val = values[i0 + i, j0 + j]
            if val > peak:
                peak = val
            if val > threshold_dn:
                oj = o0 + j
                area += 1.0
                if val >= saturation_dn:
                    saturated = 1.0
                wgt = max(signal[i0 + i, j0 + j], 0.0)
                tot += wgt
                m1u += wgt * oj
                m1v += wgt * oi
                m2u += wgt * oj * oj
                m2v += wgt * oi * oi
                cross += wgt * oi * oj
    # mean d = sum(w o) / sum(w); covariance m_uu, m_vv, m_uv about it
    du = m1u / tot
    dv = m1v / tot
    muu = m2u / tot - du * du
    mvv = m2v / tot - dv * dv
    muv = cross / tot - du * dv
    # eigenvalues half +- disc; roundness = sqrt(minor / major), 1 where undefined
    half = 0.5 * (muu + mvv)
    disc = math.sqrt(max(0.25 * (muu - mvv) ** 2 + muv * muv, 0.0))
    roundness = math.sqrt(max(half - disc, 0.0) / (half + disc))
    if not np.isfinite(roundness):
        roundness = 1.0
    return area, peak, saturated, roundness


@njit(cache=True, error_model="numpy")
def any_above(values, i0, j0, k, threshold_dn):
    """Whether a pixel of the (k, k) window values[i0:i0 + k, j0:j0 + k] is > threshold_dn."""
    for i in range(k):
        for j in range(k):
            if values[i0 + i, j0 + j] > threshold_dn:
                return True
    return False


@njit(cache=True, error_model="numpy")
def window_corner(p, k, di, dj):
    """Top-left element (i0, j0) of the (k, k) window of a (p, p) patch centred di rows and
    dj columns off the patch's centre, and whether it lies inside the patch."""
    i0 = di + p // 2 - k // 2
    j0 = dj + p // 2 - k // 2
    return i0 >= 0 and j0 >= 0 and i0 + k <= p and j0 + k <= p, i0, j0


@njit(cache=True, error_model="numpy")
def blob_centroid(out, values, signal, newton, cam, pu, pv, k, window_sigma_px, n_iterations,
                  moments):
    """centroid.centroid_windows for one blob seeded at its peak pixel (pu, pv), the centre
    of its (P, P) patch of this pass (values, signal = values - background [DN]), with
    (k, k) windows (k = 2 r + 1; newton (4, k) scratch): out (N_COLUMNS,) <- the COL_*
    values (COL_EDGE is left alone) -> True; False when a window would leave the patch
    (out is then not valid: measure again on a larger one). Without `moments` (a pass
    whose blob is measured again) COL_AREA is only 1 or 0 (a bright pixel in the final
    window or none, all the validity needs) and COL_PEAK, COL_ROUNDNESS, COL_SATURATED
    are not written.

    Steps: window at the peak -> thresholded first moment -> window re-centred there ->
    one Newton step at window_sigma_px measures the blob's sigma -> n_iterations steps
    with the weight matched to it -> re-centred once more where it moved > 0.5 px. The
    windows move at most r each time, so a patch of +-3 r always holds them.
    """
    r = k // 2
    p = values.shape[0]
    threshold = cam.threshold_dn
    _, i0, j0 = window_corner(p, k, 0, 0)
    # first moment of the bright pixels: sum(I o) / sum(I) over I > threshold
    total = 0.0
    fu = 0.0
    fv = 0.0
    for i in range(k):
        for j in range(k):
            if values[i0 + i, j0 + j] > threshold:
                wgt = signal[i0 + i, j0 + j]
                total += wgt
                fu += wgt * float(j - r)
                fv += wgt * float(i - r)
    first_u = fu / total
    first_v = fv / total
    if not np.isfinite(first_u):
        first_u = 0.0
    if not np.isfinite(first_v):
        first_v = 0.0
    cu = pu + int(np.rint(first_u))  # window centre [px]
    cv = pv + int(np.rint(first_v))
    inside, i0, j0 = window_corner(p, k, cv - pv, cu - pu)
    if not inside:
        return False
    x = pu + first_u - cu
    y = pv + first_v - cv
    x, y, flux, var = newton_centroid(signal, i0, j0, k, x, y, window_sigma_px, 1, -1.0, newton)
    sigma_blob = blob_sigma(var, window_sigma_px)
    # sigma_w = s in [1, max(r / 3.5, 1)] (the window never truncates the weight), and the
    # Newton gain 1 + s^2 / sigma_w^2
    sigma_w = min(max(sigma_blob, 1.0), max(r / 3.5, 1.0))
    gain = 1.0 + (sigma_blob / sigma_w) ** 2
    x, y, flux, var = newton_centroid(signal, i0, j0, k, x, y, sigma_w, n_iterations, gain,
                                      newton)
    if np.isfinite(x) and np.isfinite(y) and (abs(x) > 0.5 or abs(y) > 0.5):
        su = min(max(int(np.rint(x)), -r), r)
        sv = min(max(int(np.rint(y)), -r), r)
        cu += su
        cv += sv
        inside, i0, j0 = window_corner(p, k, cv - pv, cu - pu)
        if not inside:
            return False
        x, y, flux, var = newton_centroid(signal, i0, j0, k, x - su, y - sv, sigma_w,
                                          n_iterations, gain, newton)
    if moments:
        area, peak, saturated, roundness = bright_moments(values, signal, i0, j0, k, threshold,
                                                          cam.saturation_dn)
    else:
        area = 1.0 if any_above(values, i0, j0, k, threshold) else 0.0
    u = cu + x
    v = cv + y
    ok = (np.isfinite(u) and np.isfinite(v) and flux > 0 and area > 0 and abs(x) <= r
          and abs(y) <= r)
    # weighted flux of a Gaussian blob A exp(-d^2 / 2 s^2): A 2 pi s^2 sw^2 / (s^2 + sw^2)
    amplitude = flux * (sigma_blob**2 + sigma_w**2) / (2.0 * math.pi * sigma_blob**2
                                                       * sigma_w**2)
    out[COL_U] = u
    out[COL_V] = v
    out[COL_AREA] = area
    if moments:
        out[COL_PEAK] = peak - cam.background_dn
        out[COL_ROUNDNESS] = roundness
        out[COL_SATURATED] = saturated
    out[COL_OK] = 1.0 if ok else 0.0
    out[COL_SIGMA] = sigma_blob
    out[COL_AMPLITUDE] = amplitude
    out[COL_IN_PATCH] = 1.0
    return True
