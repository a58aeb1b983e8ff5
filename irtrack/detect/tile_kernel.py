"""Compiled kernels of tracking windows read straight from object-mode tiles."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from irtrack.detect.windows import AMBIGUOUS, FOUND, LOST, NO_PREDICTION

_IMPUTE_EXTRA_PX = 3  # model box of a blob: rint(centroid) +- (window_radius_px + 3), as
#                       object_frame.detect_object_frame's imputation


# ---------------------------------------------------------------- compiled kernel


@njit(cache=True, error_model="numpy")
def _model_profiles(gu, gv, u0, v0, k, m_uv, m_s, m_a, cand, n_cand, model_r):
    """gu[q, j], gv[q, j] <- the separable Gaussian model of blob cand[q] at columns
    u0 + j and rows v0 + j (gv carries the amplitude), zero beyond +-model_r of its
    rounded centroid: the model of the unsent pixels of a window or patch."""
    for q in range(n_cand):
        b = cand[q]
        ru = np.rint(m_uv[b, 0])
        rv = np.rint(m_uv[b, 1])
        for j in range(k):
            u = u0 + j
            gu[q, j] = (math.exp(-0.5 * ((u - m_uv[b, 0]) / m_s[b]) ** 2)
                        if abs(u - ru) <= model_r else 0.0)
            v = v0 + j
            gv[q, j] = (m_a[b] * math.exp(-0.5 * ((v - m_uv[b, 1]) / m_s[b]) ** 2)
                        if abs(v - rv) <= model_r else 0.0)


@njit(cache=True, error_model="numpy")
def _fill(out, tiles, lut, c, cu, cv, t, w, h, fill_dn, use_model, bg, m_uv, m_s, m_a, cand,
          n_cand, model_r, gu, gv):
    """out (k, k) float64 <- pixels of camera c around (cu, cv); unsent pixels (also beyond
    the sensor) = fill_dn, or with use_model bg + the sum of the Gaussian models of blobs
    cand[:n_cand] (each within +-model_r of its rounded centroid). gu, gv: (n, k) scratch."""
    k = out.shape[0]
    r = k // 2
    if use_model:
        _model_profiles(gu, gv, cu - r, cv - r, k, m_uv, m_s, m_a, cand, n_cand, model_r)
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
                idx = lut[c, tv, tu]
            if idx >= 0:
                out[i, j] = tiles[idx, rv, ru]
            elif use_model:
                s = 0.0
                for q in range(n_cand):
                    s += gv[q, i] * gu[q, j]
                out[i, j] = bg + s
            else:
                out[i, j] = fill_dn
            ru += 1
            if ru == t:
                ru = 0
                tu += 1


@njit(cache=True, error_model="numpy")
def _newton(signal, offsets, x, y, sigma_w, n_iter, gain):
    """centroid.newton_centroid for one blob; gain < 0 = from the weighted variance.
    Returns x, y [px, window frame], weighted flux, weighted variance [px^2]."""
    k = signal.shape[0]
    inv2s2 = 0.5 / sigma_w**2
    flux = 0.0
    var = 0.0
    wu = np.empty(k)
    wv = np.empty(k)
    pu = np.empty(k)
    pv = np.empty(k)
    ratio2 = math.exp(-2.0 * inv2s2)
    for _ in range(n_iter):
        # Gaussian weights exp(-a o^2) along the window by the recurrence
        # w[j+1] = w[j] q[j], q[j+1] = q[j] exp(-2a): three exp per axis, not k
        ou = offsets[0] - x
        ov = offsets[0] - y
        wu[0] = math.exp(-inv2s2 * (ou * ou))
        wv[0] = math.exp(-inv2s2 * (ov * ov))
        qu = math.exp(-inv2s2 * (2.0 * ou + 1.0))
        qv = math.exp(-inv2s2 * (2.0 * ov + 1.0))
        for j in range(1, k):
            wu[j] = wu[j - 1] * qu
            wv[j] = wv[j - 1] * qv
            qu *= ratio2
            qv *= ratio2
        # profiles along u (weighted by the v weights) and along v (by the u weights)
        pu[:] = 0.0
        for i in range(k):
            acc = 0.0
            wvi = wv[i]
            for j in range(k):
                sij = signal[i, j]
                pu[j] += wvi * sij
                acc += sij * wu[j]
            pv[i] = acc
        flux = 0.0
        su = 0.0
        sv = 0.0
        suu = 0.0
        svv = 0.0
        for j in range(k):
            a = wu[j] * pu[j]
            ou = offsets[j] - x
            flux += a
            su += a * ou
            suu += a * ou * ou
            b = wv[j] * pv[j]
            ov = offsets[j] - y
            sv += b * ov
            svv += b * ov * ov
        mu = su / flux
        mv = sv / flux
        if gain < 0:
            var = 0.5 * ((suu + svv) / flux - (mu * mu + mv * mv))
            step = 1.0 / (1.0 - var * 2.0 * inv2s2)
            if np.isfinite(step):
                step = min(max(step, 1.0), 4.0)
            else:
                step = 1.0
        else:
            step = gain
        x = x + step * mu
        y = y + step * mv
    return x, y, flux, var


@njit(cache=True, error_model="numpy")
def _patch_known(kp, unk, tiles, lut, c, pu, pv, t, w, h):
    """kp (P, P) <- sent pixels of camera c around (pu, pv), unk (P, P) <- not sent."""
    _fill(kp, tiles, lut, c, pu, pv, t, w, h, np.nan, False, 0.0, kp, kp[0], kp[0],
          np.zeros(0, np.int64), 0, 0, kp, kp)
    p = kp.shape[0]
    for i in range(p):
        for j in range(p):
            unk[i, j] = np.isnan(kp[i, j])


@njit(cache=True, error_model="numpy")
def _patch_pass(patch, psig, kp, unk, pu, pv, fill_dn, use_model, bg, m_uv, m_s, m_a, cand,
                n_cand, model_r, gu, gv):
    """patch (P, P) <- kp with the unsent pixels at fill_dn, or bg + the blobs' models
    (as _fill); psig <- patch - bg."""
    p = patch.shape[0]
    r = p // 2
    if use_model:
        _model_profiles(gu, gv, pu - r, pv - r, p, m_uv, m_s, m_a, cand, n_cand, model_r)
    for i in range(p):
        for j in range(p):
            if not unk[i, j]:
                val = kp[i, j]
            elif use_model:
                acc = 0.0
                for q in range(n_cand):
                    acc += gv[q, i] * gu[q, j]
                val = bg + acc
            else:
                val = fill_dn
            patch[i, j] = val
            psig[i, j] = val - bg


@njit(cache=True, error_model="numpy")
def _window(patch, psig, pu, pv, cu, cv, k, values, signal, tiles, lut, c, t, w, h, fill_dn,
            use_model, bg, m_uv, m_s, m_a, cand, n_cand, model_r, gu, gv):
    """(values, signal) (k, k) views of the window centred at (cu, cv): slices of the blob's
    patch (centred at (pu, pv)) when inside it, else filled afresh into the scratch."""
    p = patch.shape[0]
    i0 = cv - pv + p // 2 - k // 2
    j0 = cu - pu + p // 2 - k // 2
    if i0 >= 0 and j0 >= 0 and i0 + k <= p and j0 + k <= p:
        return patch[i0:i0 + k, j0:j0 + k], psig[i0:i0 + k, j0:j0 + k]
    _fill(values, tiles, lut, c, cu, cv, t, w, h, fill_dn, use_model, bg, m_uv, m_s, m_a,
          cand, n_cand, model_r, gu, gv)
    for i in range(k):
        for j in range(k):
            signal[i, j] = values[i, j] - bg
    return values[:, :], signal[:, :]


@njit(cache=True, error_model="numpy")
def _centroid(out, patch, psig, values_s, signal_s, tiles, lut, c, pu, pv, t, w, h, fill_dn,
              use_model, bg, thr, sat, m_uv, m_s, m_a, cand, n_cand, model_r, gu, gv, offsets,
              sigma_w0, n_iter, sigma_cap):
    """centroid.centroid_windows for one blob seeded at peak (pu, pv), on its patch of this
    pass; writes out[0:9] = u, v, area, peak, roundness, saturated, ok, sigma_blob,
    amplitude, and out[10] = 1 if every window was a slice of the patch (else 0)."""
    k = values_s.shape[0]
    r = k // 2
    slack = patch.shape[0] // 2 - r  # windows within +-slack of the peak are patch slices
    values, signal = _window(patch, psig, pu, pv, pu, pv, k, values_s, signal_s, tiles, lut, c,
                             t, w, h, fill_dn, use_model, bg, m_uv, m_s, m_a, cand, n_cand,
                             model_r, gu, gv)
    total = 0.0
    fu = 0.0
    fv = 0.0
    for i in range(k):
        for j in range(k):
            if values[i, j] > thr:
                wgt = signal[i, j]
                total += wgt
                fu += wgt * offsets[j]
                fv += wgt * offsets[i]
    first_u = fu / total
    first_v = fv / total
    if not np.isfinite(first_u):
        first_u = 0.0
    if not np.isfinite(first_v):
        first_v = 0.0
    cu = pu + int(np.rint(first_u))
    cv = pv + int(np.rint(first_v))
    in_patch = abs(cu - pu) <= slack and abs(cv - pv) <= slack
    values, signal = _window(patch, psig, pu, pv, cu, cv, k, values_s, signal_s, tiles, lut, c,
                             t, w, h, fill_dn, use_model, bg, m_uv, m_s, m_a, cand, n_cand,
                             model_r, gu, gv)
    x = pu + first_u - cu
    y = pv + first_v - cv
    x, y, flux, var = _newton(signal, offsets, x, y, sigma_w0, 1, -1.0)
    # centroid.blob_sigma
    s2 = var * sigma_w0**2 / (sigma_w0**2 - var)
    if not (s2 > 0 and np.isfinite(s2)):
        s2 = sigma_w0**2
    sigma_blob = min(max(math.sqrt(s2), 0.5), 3.0)
    sigma_w = min(max(sigma_blob, 1.0), sigma_cap)
    gain = 1.0 + (sigma_blob / sigma_w) ** 2
    x, y, flux, var = _newton(signal, offsets, x, y, sigma_w, n_iter, gain)
    if np.isfinite(x) and np.isfinite(y) and (abs(x) > 0.5 or abs(y) > 0.5):
        su = min(max(int(np.rint(x)), -r), r)
        sv = min(max(int(np.rint(y)), -r), r)
        cu += su
        cv += sv
        in_patch = in_patch and abs(cu - pu) <= slack and abs(cv - pv) <= slack
        values, signal = _window(patch, psig, pu, pv, cu, cv, k, values_s, signal_s, tiles,
                                 lut, c, t, w, h, fill_dn, use_model, bg, m_uv, m_s, m_a, cand,
                                 n_cand, model_r, gu, gv)
        x, y, flux, var = _newton(signal, offsets, x - su, y - sv, sigma_w, n_iter, gain)
    # bright pixels: area, peak, saturation, roundness (centroid.window_moments)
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
        for j in range(k):
            val = values[i, j]
            if val > peak:
                peak = val
            if val > thr:
                area += 1.0
                if val >= sat:
                    saturated = 1.0
                wgt = max(signal[i, j], 0.0)
                tot += wgt
                m1u += wgt * offsets[j]
                m1v += wgt * offsets[i]
                m2u += wgt * offsets[j] * offsets[j]
                m2v += wgt * offsets[i] * offsets[i]
                cross += wgt * offsets[i] * offsets[j]
    du = m1u / tot
    dv = m1v / tot
    muu = m2u / tot - du * du
    mvv = m2v / tot - dv * dv
    muv = cross / tot - du * dv
    half = 0.5 * (muu + mvv)
    disc = math.sqrt(max(0.25 * (muu - mvv) ** 2 + muv * muv, 0.0))
    roundness = math.sqrt(max(half - disc, 0.0) / (half + disc))
    if not np.isfinite(roundness):
        roundness = 1.0
    u = cu + x
    v = cv + y
    ok = (np.isfinite(u) and np.isfinite(v) and flux > 0 and area > 0 and abs(x) <= r
          and abs(y) <= r)
    amplitude = flux * (sigma_blob**2 + sigma_w**2) / (2.0 * math.pi * sigma_blob**2
                                                       * sigma_w**2)
    out[0] = u
    out[1] = v
    out[2] = area
    out[3] = peak - bg
    out[4] = roundness
    out[5] = saturated
    out[6] = 1.0 if ok else 0.0
    out[7] = sigma_blob
    out[8] = amplitude
    out[10] = 1.0 if in_patch else 0.0


@njit(cache=True, error_model="numpy")
def _opened(bright, opened):
    """2 x 2 opening of a (k, k) bool mask into `opened` (seeds.opened_mask)."""
    k = bright.shape[0]
    opened[:, :] = False
    for i in range(k - 1):
        for j in range(k - 1):
            if bright[i, j] and bright[i + 1, j] and bright[i, j + 1] and bright[i + 1, j + 1]:
                opened[i, j] = True
                opened[i + 1, j] = True
                opened[i, j + 1] = True
                opened[i + 1, j + 1] = True


@njit(cache=True, error_model="numpy")
def _tile_windows_kernel(tiles, tile_cam, tile_origin, lut, tile_px, sizes, fill_dn, bg, thr,
                         sat, pred, s, r, sigma_w0, n_iter, merge_roundness, impute_rounds,
                         edge_px, res, status, peak_px, first, kp, unk):
    """All cameras and markers: peak search, checks, centroid, imputation rounds.

    tiles (n, t, t) uint8/uint16 of all cameras; tile_cam (n,); tile_origin (n, 2) (u0, v0);
    lut (n_cams, gy, gx) int32 scratch, all -1 (restored on return); sizes (n_cams, 2) (w, h);
    pred (n_cams, n_markers, 2); outputs res (n_cams, n_markers, 10) (see _centroid),
    status int8, peak_px float64 (n_cams, n_markers, 2), first bool (first window of
    its peak pixel in the camera); kp (n_cams * n_markers, P, P) float64 and unk (same)
    bool scratch of the blob patches, P = 2 (r + 2) + 1.
    """
    t = tile_px
    n_cams, n_markers = pred.shape[0], pred.shape[1]
    for b in range(tiles.shape[0]):
        lut[tile_cam[b], tile_origin[b, 1] // t, tile_origin[b, 0] // t] = b
    k = 2 * r + 1
    offsets = np.arange(-r, r + 1).astype(np.float64)
    sigma_cap = max(r / 3.5, 1.0)
    model_r = r + _IMPUTE_EXTRA_PX
    reach = model_r + 3 * r + 2  # model box + window + two re-centrings
    ks = 2 * s + 1
    sv_ = np.empty((ks, ks))
    sb = np.empty((ks, ks), np.bool_)
    so = np.empty((ks, ks), np.bool_)
    kc = 2 * (r + 2) + 1
    cb = np.empty((kc, kc), np.bool_)
    co = np.empty((kc, kc), np.bool_)
    values = np.empty((k, k))
    signal = np.empty((k, k))
    pp = 2 * (r + 2) + 1  # blob patch: windows re-centred by up to 2 px are slices of it
    patch = np.empty((pp, pp))
    psig = np.empty((pp, pp))
    n = n_cams * n_markers
    good = np.zeros(n, np.bool_)
    pk = np.zeros((n, 2), np.int64)
    m_uv = np.zeros((n, 2))
    m_s = np.ones(n)
    m_a = np.zeros(n)
    m_on = np.zeros(n, np.bool_)
    out = np.zeros(11)
    complete = np.zeros(n, np.bool_)  # blob read no unsent pixel: imputation changes nothing
    cand = np.zeros(n_markers, np.int64)
    gu = np.zeros((n_markers, max(pp, k)))
    gv = np.zeros((n_markers, max(pp, k)))
    for c in range(n_cams):
        w, h = sizes[c, 0], sizes[c, 1]
        for m in range(n_markers):
            g = c * n_markers + m
            status[c, m] = NO_PREDICTION
            pu, pv = pred[c, m, 0], pred[c, m, 1]
            if not (pu > -0.5 and pv > -0.5 and pu < w - 0.5 and pv < h - 0.5):
                continue
            status[c, m] = LOST
            cu = int(np.rint(pu))
            cv = int(np.rint(pv))
            # 1. brightest pixel of the 2 x 2-opened bright mask in the search window
            _fill(sv_, tiles, lut, c, cu, cv, t, w, h, fill_dn[c], False, 0.0, m_uv, m_s,
                  m_a, cand, 0, 0, gu, gv)
            for i in range(ks):
                for j in range(ks):
                    sb[i, j] = sv_[i, j] > thr[c]
            _opened(sb, so)
            best = -1.0
            bi = 0
            bj = 0
            for i in range(ks):
                for j in range(ks):
                    if so[i, j] and sv_[i, j] > best:
                        best = sv_[i, j]
                        bi = i
                        bj = j
            if best < 0:
                continue
            qu = cu + bj - s
            qv = cv + bi - s
            # 2. check window (+-(r+2), the blob's patch: sent pixels, NaN where not sent,
            # which is never bright): whole blob within +-r of the peak, the same peak
            _patch_known(kp[g], unk[g], tiles, lut, c, qu, qv, t, w, h)
            cv_ = kp[g]
            fill_bright = fill_dn[c] > thr[c]
            for i in range(kc):
                for j in range(kc):
                    cb[i, j] = (cv_[i, j] > thr[c]) or (fill_bright and unk[g, i, j])
            _opened(cb, co)
            extends = False
            best = -1.0
            bi = 0
            bj = 0
            for i in range(1, kc - 1):
                for j in range(1, kc - 1):
                    if not co[i, j]:
                        continue
                    if i == 1 or j == 1 or i == kc - 2 or j == kc - 2:
                        extends = True
                    elif (fill_dn[c] if unk[g, i, j] else cv_[i, j]) > best:
                        best = fill_dn[c] if unk[g, i, j] else cv_[i, j]
                        bi = i
                        bj = j
            if extends or bi != r + 2 or bj != r + 2:
                status[c, m] = AMBIGUOUS
                continue
            good[g] = True
            pk[g, 0] = qu
            pk[g, 1] = qv
    # 3. centroids: first pass with unsent pixels at the background, then imputation
    for rnd in range(impute_rounds + 1):
        for c in range(n_cams):
            lo = c * n_markers
            hi = lo + n_markers
            for g in range(lo, hi):
                if not good[g]:
                    continue
                m = g - lo
                if rnd > 0 and complete[g]:
                    continue  # its windows lie in sent pixels: the first pass is exact
                n_cand = 0
                if rnd > 0:  # models that can reach this blob's windows
                    for g2 in range(lo, hi):
                        if m_on[g2] and abs(np.rint(m_uv[g2, 0]) - pk[g, 0]) <= reach \
                                and abs(np.rint(m_uv[g2, 1]) - pk[g, 1]) <= reach:
                            cand[n_cand] = g2
                            n_cand += 1
                _patch_pass(patch, psig, kp[g], unk[g], pk[g, 0], pk[g, 1], fill_dn[c],
                            rnd > 0, bg[c], m_uv, m_s, m_a, cand, n_cand, model_r, gu, gv)
                _centroid(out, patch, psig, values, signal, tiles, lut, c, pk[g, 0], pk[g, 1],
                          t, sizes[c, 0], sizes[c, 1], fill_dn[c], rnd > 0, bg[c], thr[c],
                          sat[c], m_uv, m_s, m_a, cand, n_cand, model_r, gu, gv, offsets,
                          sigma_w0, n_iter, sigma_cap)
                for q in range(10):
                    res[c, m, q] = out[q]
                if rnd == 0:
                    complete[g] = out[10] > 0 and not unk[g].any()
        if rnd == impute_rounds or complete[good].all():
            break
        for c in range(n_cams):  # models of this pass, each blob (peak pixel) once
            lo = c * n_markers
            for g in range(lo, lo + n_markers):
                m = g - lo
                on = good[g] and res[c, m, 6] > 0
                if on:
                    for g2 in range(lo, g):
                        if good[g2] and pk[g2, 0] == pk[g, 0] and pk[g2, 1] == pk[g, 1]:
                            on = False
                            break
                m_on[g] = on
                m_uv[g, 0] = res[c, m, 0]
                m_uv[g, 1] = res[c, m, 1]
                m_s[g] = res[c, m, 7]
                m_a[g] = res[c, m, 8]
    for c in range(n_cams):
        w, h = sizes[c, 0], sizes[c, 1]
        lo = c * n_markers
        for g in range(lo, lo + n_markers):
            if not good[g]:
                continue
            m = g - lo
            if res[c, m, 4] < merge_roundness:  # elongated: maybe merged, full search
                status[c, m] = AMBIGUOUS
                continue
            if res[c, m, 6] <= 0:
                continue  # LOST
            status[c, m] = FOUND
            peak_px[c, m, 0] = pk[g, 0]
            peak_px[c, m, 1] = pk[g, 1]
            u, v = res[c, m, 0], res[c, m, 1]
            if u < edge_px or v < edge_px or u > w - 1 - edge_px or v > h - 1 - edge_px:
                res[c, m, 9] = 1.0
            else:
                res[c, m, 9] = 0.0
            first[c, m] = True
            for g2 in range(lo, g):
                if status[c, g2 - lo] == FOUND and pk[g2, 0] == pk[g, 0] \
                        and pk[g2, 1] == pk[g, 1]:
                    first[c, m] = False
                    break
    for b in range(tiles.shape[0]):
        lut[tile_cam[b], tile_origin[b, 1] // t, tile_origin[b, 0] // t] = -1
