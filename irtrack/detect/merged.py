"""Groups that are not a simple blob: merged-LED test and multi-Gaussian split.

Takes one group of opened bright pixels (irtrack.detect.seeds) that reaches beyond
+-window_radius_px of its peak or is elongated (roundness below `merge_roundness`),
with its frame ((h, w) uint8/uint16, pixels (u, v)) and `Levels` [DN]; gives
observations ((u_px, v_px), area_px, peak_dn, roundness, flags) or peak pixels of
simple blobs, added to the image's `Group`.

The careful path (`resolve_group`): 3 x 3 closing and connected components on a crop;
a component with two local maxima, or elongated and fitted better by two LEDs than by
one (chi^2 test), is split by a multi-Gaussian least-squares fit (`fit_gaussians`:
FLAG_MERGED | FLAG_SPLIT) or, when it cannot be, reported once with FLAG_MERGED, never
silently; a single large blob gets its grey-level first moment.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.optimize import least_squares

from irtrack.detect.levels import DetectorConfig, Levels
from irtrack.detect.seeds import Group
from irtrack.records.detections import FLAG_EDGE, FLAG_MERGED, FLAG_SATURATED, FLAG_SPLIT


def resolve_group(image, levels: Levels, cfg: DetectorConfig, box, cluster_uv, group: Group):
    """One coarse group that is not a simple blob: closing, components, single or merged.

    box = (u0, v0, u1, v1) inclusive bbox of the group's opened pixels; cluster_uv
    (m, 2) those pixels. Only components holding one of them are taken (a crop may
    show a piece of a neighbouring group). A simple blob's peak pixel is appended to
    group.peaks, every other observation to group.extra.
    """
    h, w = image.shape
    m = cfg.window_radius_px + 2
    r1 = cfg.window_radius_px  # a simple blob lies within +-r of its peak
    u0, v0 = max(int(box[0]) - m, 0), max(int(box[1]) - m, 0)
    u1, v1 = min(int(box[2]) + m, w - 1), min(int(box[3]) + m, h - 1)
    crop = image[v0 : v1 + 1, u0 : u1 + 1]
    opened = np.zeros(crop.shape, dtype=bool)
    opened[cluster_uv[:, 1] - v0, cluster_uv[:, 0] - u0] = True
    closed = cv2.morphologyEx(opened.astype(np.uint8), cv2.MORPH_CLOSE,
                              np.ones((3, 3), np.uint8))
    n_lab, labels = cv2.connectedComponents(closed, connectivity=8)
    values_crop = crop.astype(np.float64)
    for k in range(1, n_lab):
        comp = (labels == k) & opened
        if not comp.any():
            continue
        vv, uu = np.nonzero(comp)  # raster order
        values = values_crop[vv, uu]
        best = int(np.argmax(values))
        peak = np.array([uu[best] + u0, vv[best] + v0], dtype=np.int64)
        wgt = np.maximum(values - levels.background_dn, 0.0)
        fu, fv = uu + u0, vv + v0
        roundness, cu, cvv = _moments_roundness(fu, fv, wgt)
        maxima = _maxima(values_crop, labels == k, levels)
        fits = (fu.min() >= peak[0] - r1 and fu.max() <= peak[0] + r1
                and fv.min() >= peak[1] - r1 and fv.max() <= peak[1] + r1)
        verdict, centres = "single", None
        if roundness < cfg.merge_roundness or len(maxima) >= 2:
            maxima_uv = [(mu + u0, mv + v0, height) for mu, mv, height in maxima]
            verdict, centres = fit_gaussians(image, levels, fu, fv, wgt, maxima_uv, cfg)
        if verdict == "single" and fits:
            group.peaks.append(peak[None])
            continue
        flags = _blob_flags(image, levels, fu, fv, wgt)
        if verdict == "single":  # one big blob: grey-level first moment over the blob
            group.extra.append(((cu, cvv), float(len(fu)), float(wgt.max()), roundness, flags))
        elif verdict == "split" and cfg.split_merged:
            area = float(len(fu)) / len(centres)
            group.extra.extend(((cu_i, cv_i), area, amp, roundness,
                                flags | FLAG_MERGED | FLAG_SPLIT) for cu_i, cv_i, amp in centres)
        else:  # merged and not split: reported once, flagged, never silently
            group.extra.append(((cu, cvv), float(len(fu)), float(wgt.max()), roundness,
                                flags | FLAG_MERGED))


def _maxima(values, comp, levels):
    """Local maxima of a 3 x 3 box-smoothed crop inside one component.

    values: (h, w) float64 crop [DN]; comp: (h, w) bool component mask.
    Returns [(u, v, height_dn)] in crop pixels, highest first; plateaus count once;
    a secondary maximum counts when >= 25 % of the highest and separated from it
    by a dip below 90 % of its own height.
    """
    smooth = cv2.blur(values, (3, 3), borderType=cv2.BORDER_REPLICATE)
    dil = cv2.dilate(smooth, np.ones((3, 3), np.uint8))
    is_max = (smooth >= dil) & comp & (values > levels.threshold_dn)
    if not is_max.any():
        return []
    n, lab = cv2.connectedComponents(is_max.astype(np.uint8), connectivity=8)
    found = []
    for k in range(1, n):
        vv, uu = np.nonzero(lab == k)
        found.append((float(uu.mean()), float(vv.mean()),
                      float(smooth[vv[0], uu[0]] - levels.background_dn)))
    found.sort(key=lambda t: -t[2])
    top = found[0]
    keep = [top]
    for cand in found[1:]:
        if cand[2] < 0.25 * top[2]:
            continue
        ok = True
        for kept in keep:
            t = np.linspace(0.0, 1.0, 12)
            lu = kept[0] + t * (cand[0] - kept[0])
            lv = kept[1] + t * (cand[1] - kept[1])
            line = smooth[np.rint(lv).astype(int), np.rint(lu).astype(int)] - levels.background_dn
            if line.min() > 0.9 * cand[2] or math.hypot(cand[0] - kept[0],
                                                          cand[1] - kept[1]) < 2.0:
                ok = False
                break
        if ok:
            keep.append(cand)
    return keep


def _moments_roundness(u, v, wgt):
    """(roundness, mean u, mean v) of weighted pixels."""
    s = wgt.sum()
    if s <= 0:
        return 1.0, float(u.mean()), float(v.mean())
    mu, mv = (wgt * u).sum() / s, (wgt * v).sum() / s
    uu = (wgt * (u - mu) ** 2).sum() / s
    vv = (wgt * (v - mv) ** 2).sum() / s
    uv = (wgt * (u - mu) * (v - mv)).sum() / s
    half = 0.5 * (uu + vv)
    disc = math.sqrt(max(0.25 * (uu - vv) ** 2 + uv**2, 0.0))
    major = half + disc
    roundness = math.sqrt(max(half - disc, 0.0) / major) if major > 0 else 1.0
    return roundness, float(mu), float(mv)


def _blob_flags(image, levels, u, v, wgt) -> int:
    """FLAG_EDGE if a pixel (u, v) of the blob is on the image border, FLAG_SATURATED if
    one (wgt above background [DN]) reaches the saturation level."""
    flags = 0
    if (u.min() == 0 or v.min() == 0 or u.max() == image.shape[1] - 1
            or v.max() == image.shape[0] - 1):
        flags |= FLAG_EDGE
    if (wgt + levels.background_dn >= levels.saturation_dn).any():
        flags |= FLAG_SATURATED
    return flags


def fit_gaussians(image, levels: Levels, u, v, wgt, maxima, config: DetectorConfig):
    """Decide whether a blob holds several LEDs, and split it by a multi-Gaussian fit.

    Args:
        image: (h, w) frame; u, v, wgt: (m,) pixels of the blob and their grey level
            above background [DN]; maxima: [(u, v, height_dn)] local maxima [px].
    Model: b + sum_i A_i exp(-|x - c_i|^2 / (2 s^2)) over the blob's bbox + 3 px,
    saturated pixels left out; k = number of maxima (<= max_split), or 2 starting at
    the moments +- the spread along the major axis when there is one maximum.
    Returns (verdict, centres): ("split", [(u_px, v_px, amplitude_dn)]) when the k-LED
    fit explains the blob better than one LED by more than `split_min_chi2` (chi^2 in
    units of the k-fit's residual variance) with amplitudes > half the threshold
    contrast and centres >= 1 sigma apart; ("single", None) when one LED explains it
    (one maximum only); ("merged", None) when it holds several LEDs but cannot be split.
    """
    h, w = image.shape
    u0, u1 = max(int(u.min()) - 3, 0), min(int(u.max()) + 3, w - 1)
    v0, v1 = max(int(v.min()) - 3, 0), min(int(v.max()) + 3, h - 1)
    patch = image[v0 : v1 + 1, u0 : u1 + 1].astype(np.float64)
    pv, pu = np.mgrid[v0 : v1 + 1, u0 : u1 + 1]
    use = patch < levels.saturation_dn
    several = len(maxima) >= 2
    fallback = ("merged", None) if several else ("single", None)
    if use.sum() < 16:
        return fallback
    x, y, z = pu[use].astype(np.float64), pv[use].astype(np.float64), patch[use]
    s_tot = wgt.sum()
    mu, mv = (wgt * u).sum() / s_tot, (wgt * v).sum() / s_tot
    cov = np.cov(np.stack([u, v]), aweights=np.maximum(wgt, 1e-9))
    evals, evecs = np.linalg.eigh(cov)
    sigma0 = float(np.clip(math.sqrt(max(evals[0], 0.25)), 0.7, 4.0))
    amp = float(wgt.max())
    if several:
        starts = [(m[0], m[1], m[2]) for m in maxima[: config.max_split]]
    else:
        half = math.sqrt(max(evals[1] - evals[0], 0.25))
        e = evecs[:, 1]
        starts = [(mu + half * e[0], mv + half * e[1], amp),
                  (mu - half * e[0], mv - half * e[1], amp)]
    box = (u0 - 1.0, v0 - 1.0, u1 + 1.0, v1 + 1.0)
    multi = _fit_k(x, y, z, levels.background_dn, sigma0, starts, box)
    if multi is None:
        return fallback
    p, cost_k = multi
    k = len(starts)
    s = p[1]
    centres = [(p[3 + 3 * i], p[4 + 3 * i], p[2 + 3 * i]) for i in range(k)]
    min_amp = 0.5 * (levels.threshold_dn - levels.background_dn)
    distinct = all(a >= min_amp for _, _, a in centres) and all(
        math.hypot(centres[i][0] - centres[j][0], centres[i][1] - centres[j][1]) >= s
        for i in range(k) for j in range(i + 1, k))
    if not distinct:
        return fallback
    if not several:
        single = _fit_k(x, y, z, levels.background_dn, sigma0, [(mu, mv, amp)], box)
        if single is not None:
            dof = max(len(z) - len(p), 1)
            residual_var = max(2.0 * cost_k / dof, 1e-12)
            if 2.0 * (single[1] - cost_k) / residual_var < config.split_min_chi2:
                return "single", None
    return "split", centres


def _fit_k(x, y, z, background, sigma0, starts, box):
    """Least-squares fit of len(starts) round Gaussians of one sigma + background.

    x, y, z: (m,) pixel coordinates [px] and grey levels [DN]; starts [(u, v, amp)];
    box (u0, v0, u1, v1) bounds of the centres. Returns (params, cost) or None;
    params = [b, s, A1, u1, v1, A2, ...], cost = 0.5 * sum(residual^2).
    """
    k = len(starts)
    p0 = [background, sigma0]
    for su, sv, a in starts:
        p0 += [max(a, 1.0), su, sv]
    lower = np.array([-np.inf, 0.3] + [0.0, box[0], box[1]] * k)
    upper = np.array([np.inf, 6.0] + [np.inf, box[2], box[3]] * k)
    p0 = np.clip(np.array(p0), lower + 1e-6, upper - 1e-6)

    def parts(p):
        inv = 0.5 / p[1] ** 2
        out = []
        for i in range(k):
            a, cu, cv = p[2 + 3 * i : 5 + 3 * i]
            d2 = (x - cu) ** 2 + (y - cv) ** 2
            out.append((a, cu, cv, d2, np.exp(-inv * d2)))
        return out

    def residual(p):
        model = np.full_like(z, p[0])
        for a, _, _, _, g in parts(p):
            model += a * g
        return model - z

    def jacobian(p):
        jac = np.zeros((len(z), len(p)))
        jac[:, 0] = 1.0
        s = p[1]
        for i, (a, cu, cv, d2, g) in enumerate(parts(p)):
            jac[:, 2 + 3 * i] = g
            jac[:, 3 + 3 * i] = a * g * (x - cu) / s**2
            jac[:, 4 + 3 * i] = a * g * (y - cv) / s**2
            jac[:, 1] += a * g * d2 / s**3
        return jac

    try:
        fit = least_squares(residual, p0, jac=jacobian, bounds=(lower, upper), method="trf",
                            x_scale="jac", max_nfev=200)
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not fit.success:
        return None
    return fit.x, float(fit.cost)

