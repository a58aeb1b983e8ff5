"""Seeded closed-loop runs whose commands are pinned by tests/controller/data/*.npz.

Only stable loops are pinned, so that a last-bit difference between library builds (BLAS,
LAPACK, numpy's summation order) stays a last-bit difference in the commands instead of
growing: the horizon law, and the literal law in the implicit reading of eq. (20)
(``kd_form="implicit"``, error roots inside the unit circle). The literal law as printed
(eq. 21, kd = 1.5 at 60 Hz: a root at -1.74) amplifies a 1e-14 relative change of one
measurement to ~4 deg within 1250 steps, so its commands cannot be pinned across machines;
its behaviour is tested in test_imndi.py instead.

``horizon_2x2`` was recorded with the unoptimised controllers (commit 8962a35); the two
literal runs with the controllers of the commit that added them. Re-record with
``python -m tests.controller._reference_runs`` from the repository root, only for a deliberate
change of the law, and say so in the commit.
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
            ImndiController(config=ImndiConfig(seed=4, identify_after_samples=20,
                                               kd_form="implicit")),
            k22, 3000, seed=10, nan_every=13,
        ),
        "literal_3x2": run_closed_loop(
            ImndiController(3, 2, config=ImndiConfig(seed=5, window=7, kd_form="implicit")),
            k32, 1500, seed=11,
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
