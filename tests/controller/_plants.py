"""A known linear 2x2 discrete plant for controller tests (mm, deg, 60 Hz samples)."""

import numpy as np

DT = 1.0 / 60.0
K_STATIC = np.array([[0.2, 0.04], [0.04, 0.2]])  # mm/deg


def reference(t_s, omega=3.0):
    return 4.0 * np.array([np.sin(omega * t_s), np.sin(omega * t_s + 0.5)])


def run_linear(ctrl, n=1200, omega=3.0, a=0.7, nan_every=0):
    """x[t+1] = a x[t] + (1 - a) K u[t]; returns (rms error over the 2nd half mm, u (n, 2))."""
    b = K_STATIC * (1.0 - a)
    x = np.zeros(2)
    err, us = [], []
    for t in range(n):
        ts = t * DT
        preview = np.array([reference(ts + k * DT, omega) for k in range(ctrl.preview_steps + 1)])
        y = np.full(2, np.nan) if nan_every and t % nan_every == nan_every - 1 else x.copy()
        u = ctrl.step(y, reference(ts, omega), preview if ctrl.preview_steps else None)
        x = a * x + b @ u
        err.append(x - reference(ts + DT, omega))
        us.append(u)
    err = np.array(err)
    return float(np.sqrt(np.mean(err[n // 2 :] ** 2))), np.array(us)
