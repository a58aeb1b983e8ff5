"""Seeded closed-loop runs whose commands are pinned by tests/controller/data/*.npz.

The fixture was recorded with the unoptimised controllers (commit 8962a35) by
``python -m tests.controller._reference_runs`` from the repository root; the speed work on
controller/ must reproduce the commands to ~1e-12 deg.
"""

import math
from pathlib import Path

import numpy as np

from controller import HorizonConfig, HorizonImndiController, ImndiConfig, ImndiController

FIXTURE = Path(__file__).parent / "data" / "imndi_reference_u.npz"


def run_closed_loop(ctrl, k_static, n, seed, nan_every=0, a=0.7):
    """x[t+1] = a x + (1 - a) K u + noise on a sine reference; returns u (n, m) deg."""
    rng = np.random.default_rng(seed)
    p = k_static.shape[0]
    b = (1.0 - a) * k_static
    x = np.zeros(p)
    phase = 0.5 * np.arange(p)
    us = np.empty((n, k_static.shape[1]))
    for t in range(n):
        ts = np.arange(ctrl.preview_steps + 1) / 60.0 + t / 60.0
        preview = 4.0 * np.sin(3.0 * ts[:, None] + phase)
        y = x + rng.normal(0.0, 0.01, p)
        if nan_every and t % nan_every == nan_every - 1:
            y[0] = np.nan
        us[t] = ctrl.step(y, preview[0], preview if ctrl.preview_steps else None)
        x = a * x + b @ us[t] + 0.002 * np.sin(0.1 * t)
    return us


def reference_runs() -> dict[str, np.ndarray]:
    """The pinned scenarios: name -> u (n, m), deg."""
    k22 = np.array([[0.2, 0.04], [0.04, 0.2]])
    k32 = np.array([[0.2, 0.04], [0.04, 0.2], [0.1, -0.1]])
    return {
        "literal_2x2": run_closed_loop(
            ImndiController(config=ImndiConfig(seed=4, identify_after_samples=20)),
            k22, 3000, seed=10, nan_every=13,
        ),
        "literal_3x2": run_closed_loop(
            ImndiController(3, 2, config=ImndiConfig(seed=5, window=7)), k32, 1500, seed=11,
        ),
        "horizon_2x2": run_closed_loop(
            HorizonImndiController(config=HorizonConfig(  # the recorded white warm-up noise
                warmup_samples=120, seed=6, exploration_bandwidth_hz=math.inf,
                exploration_rate_deg_s=math.inf, coast_samples=0)),  # and hold when missing
            k22, 1500, seed=12, nan_every=17,
        ),
    }


if __name__ == "__main__":
    np.savez_compressed(FIXTURE, **reference_runs())
