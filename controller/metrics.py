"""Tracking metrics of Sun et al. 2022 (Fig. 8, Tables I-II).

On the plot of measurement (vertical) against reference (horizontal) over a steady cycle, with
the ideal segment from (-A, -A) to (A, A):
- W_b: length of the horizontal segment through y = 0 between the two branches of the loop
  (the branch where the reference rises and the one where it falls); ideal 0.
- L_b: length of the part of the ideal segment that the response reaches,
  sqrt(2) (min(max y, A) - max(min y, -A)); ideal 2 sqrt(2) A. This is SPEC.md section 4's
  robust form ("reach"): on a backlash loop the crossings of the loop with the ideal segment
  lie where the loop turns at its tips, so it equals the crossing definition there, and it
  stays defined on a near-ideal loop that crosses the diagonal only at the origin.
Each cycle is resampled on a uniform phase grid of the reference. The steady cycle is the
phase-locked average of all cycles (default; per-cycle loops of a near-ideal controller are
noise-dominated: they cross the diagonal many times and their L_b jumps by ~1 mm from cycle to
cycle), lightly smoothed; the branches are interpolated to find the crossings. Per-cycle values
(and their median, method="median") are reported as well.
Arrays: (n,) samples in time order, mm; phase in rad (reference = A sin(phase)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.errors import ControllerError


@dataclass(frozen=True)
class LoopMetrics:
    """W_b and L_b (mm) of the steady cycle, and per cycle (n_cycles,)."""

    W_b_mm: float
    L_b_mm: float
    W_b_per_cycle_mm: np.ndarray
    L_b_per_cycle_mm: np.ndarray
    method: str = "average"


def _circular_smooth(y: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return y
    kernel = np.ones(width) / width
    pad = width
    yp = np.concatenate([y[-pad:], y, y[:pad]])
    return np.convolve(yp, kernel, mode="same")[pad:-pad]


def _crossings(s: np.ndarray, d: np.ndarray, closed: bool) -> np.ndarray:
    """Values of s (n,) interpolated where d (n,) changes sign (closed: include wrap)."""
    if closed:
        s = np.append(s, s[0])
        d = np.append(d, d[0])
    sign_change = (d[:-1] == 0) | (np.signbit(d[:-1]) != np.signbit(d[1:]))
    i = np.nonzero(sign_change)[0]
    d0, d1 = d[i], d[i + 1]
    frac = np.where(d0 == d1, 0.0, d0 / np.where(d0 == d1, 1.0, d0 - d1))
    return s[i] + frac * (s[i + 1] - s[i])


def loop_geometry(
    x_mm: np.ndarray, y_mm: np.ndarray, phase_rad: np.ndarray, amplitude_mm: float
) -> dict[str, float]:
    """Where W_b and L_b are measured on one closed cycle (uniform phase grid).

    x_mm, y_mm (M,) reference and measurement at phase_rad (M,) uniform over [0, 2 pi) of the
    reference x = A sin(phase): the rising branch is where cos(phase) > 0. Returns x_rise_mm,
    x_fall_mm (x where each branch crosses y = 0; W_b = |x_rise - x_fall|; NaN where a branch
    does not cross) and s_lo_mm, s_hi_mm (the ends of the part of the ideal segment that the
    response reaches, as the coordinate along the diagonal: sqrt(2) max(min y, -A) and
    sqrt(2) min(max y, A); L_b = s_hi - s_lo).
    """
    rising = np.cos(phase_rad) > 0
    w = []
    for branch in (rising, ~rising):
        idx = np.nonzero(branch)[0]
        # order each branch along its own travel (contiguous in circular phase)
        start = idx[np.argmax(np.diff(np.concatenate([[idx[-1] - len(phase_rad)], idx])))]
        order = np.roll(idx, -int(np.nonzero(idx == start)[0][0]))
        xs = _crossings(x_mm[order], y_mm[order], closed=False)
        w.append(float(np.median(xs)) if xs.size else float("nan"))
    s_lo = np.sqrt(2.0) * max(float(np.min(y_mm)), -amplitude_mm)
    s_hi = np.sqrt(2.0) * min(float(np.max(y_mm)), amplitude_mm)
    return {"x_rise_mm": w[0], "x_fall_mm": w[1], "s_lo_mm": s_lo, "s_hi_mm": s_hi}


def cycle_metrics(
    x_mm: np.ndarray, y_mm: np.ndarray, phase_rad: np.ndarray, amplitude_mm: float
) -> tuple[float, float]:
    """(W_b, L_b) in mm of one closed cycle sampled on a uniform phase grid (see
    ``loop_geometry`` for the arguments)."""
    g = loop_geometry(x_mm, y_mm, phase_rad, amplitude_mm)
    return abs(g["x_rise_mm"] - g["x_fall_mm"]), max(g["s_hi_mm"] - g["s_lo_mm"], 0.0)


def steady_cycle(
    ref_mm: np.ndarray, meas_mm: np.ndarray, phase_rad: np.ndarray, grid: int = 720,
    smooth_deg: float = 6.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phase-locked mean cycle: (phase (grid,), ref (grid,), smoothed meas (grid,)), mm."""
    ok = np.isfinite(meas_mm) & np.isfinite(ref_mm)
    ref_mm, meas_mm, phase_rad = ref_mm[ok], meas_mm[ok], phase_rad[ok]
    two_pi = 2.0 * np.pi
    first = np.ceil(phase_rad[0] / two_pi)
    n_cycles = int(np.floor(phase_rad[-1] / two_pi) - first)
    if n_cycles < 1:
        raise ControllerError("need at least one full reference cycle; record longer")
    theta = np.arange(grid) * two_pi / grid
    ph = (first + np.arange(n_cycles))[:, None] * two_pi + theta
    x = np.interp(ph, phase_rad, ref_mm).mean(axis=0)
    y = np.interp(ph, phase_rad, meas_mm).mean(axis=0)
    width = 2 * int(round(smooth_deg / 360.0 * grid / 2.0)) + 1
    return theta, x, _circular_smooth(y, width)


def backlash_metrics(
    ref_mm: np.ndarray, meas_mm: np.ndarray, phase_rad: np.ndarray, amplitude_mm: float,
    grid: int = 720, smooth_deg: float = 6.0, method: str = "average",
) -> LoopMetrics:
    """W_b, L_b (mm) of the loops meas vs ref over every full reference cycle in the data.

    ref_mm, meas_mm, phase_rad (n,) in time order; phase unwrapped, increasing (reference =
    A sin(phase)); NaN samples of meas are dropped. Each cycle is resampled on ``grid`` phase
    points and smoothed with a circular moving average of ``smooth_deg``. method: "average"
    (metrics of the phase-locked mean cycle) or "median" (median of the per-cycle metrics).
    """
    if method not in ("average", "median"):
        raise ControllerError(f"method must be 'average' or 'median', found {method!r}")
    ref_mm, meas_mm, phase_rad = (np.asarray(a, dtype=float) for a in (ref_mm, meas_mm, phase_rad))
    if not (ref_mm.shape == meas_mm.shape == phase_rad.shape) or ref_mm.ndim != 1:
        raise ControllerError(
            f"ref, meas and phase must be (n,) of one n, found {ref_mm.shape}, {meas_mm.shape}, "
            f"{phase_rad.shape}"
        )
    if amplitude_mm <= 0:
        raise ControllerError(f"amplitude_mm must be > 0, found {amplitude_mm}")
    ok = np.isfinite(meas_mm) & np.isfinite(ref_mm) & np.isfinite(phase_rad)
    ref_mm, meas_mm, phase_rad = ref_mm[ok], meas_mm[ok], phase_rad[ok]
    if np.any(np.diff(phase_rad) <= 0):
        raise ControllerError("phase_rad must increase strictly (unwrapped reference phase)")
    two_pi = 2.0 * np.pi
    first = np.ceil(phase_rad[0] / two_pi)
    last = np.floor(phase_rad[-1] / two_pi)
    n_cycles = int(last - first)
    if n_cycles < 1:
        raise ControllerError(
            f"need at least one full reference cycle, found phase span "
            f"{phase_rad[-1] - phase_rad[0]:.2f} rad; record longer"
        )
    theta = np.arange(grid) * two_pi / grid
    width = 2 * int(round(smooth_deg / 360.0 * grid / 2.0)) + 1  # odd: no phase shift
    w_all, l_all, xs, ys = [], [], [], []
    for c in range(n_cycles):
        ph = (first + c) * two_pi + theta
        x = np.interp(ph, phase_rad, ref_mm)
        y = np.interp(ph, phase_rad, meas_mm)
        xs.append(x)
        ys.append(y)
        w_b, l_b = cycle_metrics(x, _circular_smooth(y, width), theta, amplitude_mm)
        w_all.append(w_b)
        l_all.append(l_b)
    w_arr, l_arr = np.array(w_all), np.array(l_all)
    if method == "median":
        w_b, l_b = float(np.nanmedian(w_arr)), float(np.nanmedian(l_arr))
    else:
        x_mean = np.mean(xs, axis=0)
        y_mean = _circular_smooth(np.mean(ys, axis=0), width)
        w_b, l_b = cycle_metrics(x_mean, y_mean, theta, amplitude_mm)
    return LoopMetrics(w_b, l_b, w_arr, l_arr, method)


def rms_error(ref_mm: np.ndarray, meas_mm: np.ndarray) -> float:
    """RMS of meas - ref (mm) over the samples where both are finite; (n,) or (n, p) -> scalar
    (for (n, p): the mean of the per-channel RMS, as the paper's tables)."""
    err = np.asarray(meas_mm, float) - np.asarray(ref_mm, float)
    if err.ndim == 1:
        err = err[:, None]
    per = [np.sqrt(np.mean(col[np.isfinite(col)] ** 2)) for col in err.T]
    return float(np.mean(per))


def improvement_percent(baseline: float, value: float) -> float:
    """100 (baseline - value) / baseline: how much smaller value is than baseline, %."""
    if not baseline > 0:
        raise ControllerError(f"baseline must be > 0, found {baseline}")
    return 100.0 * (baseline - value) / baseline


def command_rates(u_deg: np.ndarray, dt_s: float, reversal_deg: float = 0.5
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Total variation (deg/s) and reversals per second of each command column.

    u_deg (K, m) commands at a fixed sample time dt_s (NaN samples left out). Total variation:
    sum |u[k] - u[k-1]| over the samples, divided by their duration. A reversal: the command
    turns back by more than reversal_deg from its last extreme (a hysteresis, so that noise
    smaller than reversal_deg on a steady command counts none). Returns two (m,) arrays.
    """
    u = np.asarray(u_deg, dtype=float)
    if u.ndim != 2 or not dt_s > 0 or not reversal_deg > 0:
        raise ControllerError(f"expected u_deg (K, m), dt_s > 0 and reversal_deg > 0, found"
                              f" {u.shape}, {dt_s}, {reversal_deg}")
    tv, rev = np.zeros(u.shape[1]), np.zeros(u.shape[1])
    for j, col in enumerate(u.T):
        col = col[np.isfinite(col)]
        if col.size < 2:
            tv[j] = rev[j] = np.nan
            continue
        duration_s = (col.size - 1) * dt_s
        tv[j] = np.abs(np.diff(col)).sum() / duration_s
        extreme, direction, count = col[0], 0, 0
        for v in col[1:].tolist():
            if direction >= 0 and v > extreme or direction <= 0 and v < extreme:
                extreme = v  # further along the current direction (or the first motion)
                if direction == 0 and abs(v - col[0]) > reversal_deg:
                    direction = 1 if v > col[0] else -1
            elif abs(v - extreme) > reversal_deg:
                count += 1
                direction, extreme = -direction, v
        rev[j] = count / duration_s
    return tv, rev
