"""Median microseconds per controller step (p = m = 2), goal <= 50 us for IM-NDI (N = 50).

    python benchmarks/bench_controller.py

Prints medians over repeated steps on a stable random plant, and ratios against a baseline
measured in the same process (one RLS update alone, and one FF step), so the figures travel
between machines. To compare two versions of the controller, run both in the same conditions:
``git archive <commit> controller | tar -x -C /tmp/other`` then
``PYTHONPATH=/tmp/other python benchmarks/bench_controller.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # a controller step is single-threaded

import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from controller import (  # noqa: E402
    FeedForward,
    HorizonConfig,
    HorizonImndiController,
    ImndiConfig,
    ImndiController,
    IncrementalModel,
)


def _median_us(fn, n: int = 3000, repeats: int = 5) -> float:
    medians = []
    for _ in range(repeats):
        times = np.empty(n)
        for i in range(n):
            t0 = time.perf_counter()
            fn(i)
            times[i] = time.perf_counter() - t0
        medians.append(float(np.median(times)))
    return 1e6 * statistics.median(medians)


def _driver(ctrl, rng):
    y = np.zeros(2)
    k = np.array([[0.2, 0.04], [0.04, 0.2]]) * 0.3
    prev = np.zeros((getattr(ctrl, "preview_steps", 0) + 1, 2))

    def step(i):
        nonlocal y
        r = 4.0 * np.sin(0.05 * i) * np.ones(2)
        u = ctrl.step(y + rng.normal(0, 0.01, 2), r, prev if ctrl.preview_steps else None)
        y = 0.7 * y + k @ u

    return step


def main() -> None:
    rng = np.random.default_rng(0)
    model = IncrementalModel(2, 2, 50, 0.99995, 1e3)
    z = rng.normal(size=model.n)

    def rls(i):
        model.z[:] = z
        model._update(rng.normal(size=2) * 0.01)

    rls_us = _median_us(rls)
    ff_us = _median_us(_driver(FeedForward(np.array([[0.2, 0.04], [0.04, 0.2]])), rng))
    lit_us = _median_us(_driver(ImndiController(2, 2, ImndiConfig()), rng))
    hor = HorizonImndiController(2, 2, HorizonConfig(warmup_samples=0))
    hor_us = _median_us(_driver(hor, rng), n=1000)
    hor50 = HorizonImndiController(2, 2, HorizonConfig(warmup_samples=0, window=50))
    hor50_us = _median_us(_driver(hor50, rng), n=1000)
    print(f"RLS update alone (N=50, p=m=2, 200x200 Cov): {rls_us:7.1f} us")
    print(f"FF step:                                      {ff_us:7.1f} us")
    print(f"IM-NDI literal step (N=50, eq. 23 + RLS):     {lit_us:7.1f} us "
          f"(goal <= 50 us; {lit_us / rls_us:.2f} x RLS, {lit_us / ff_us:.1f} x FF)")
    print(f"IM-NDI horizon step (N=10, H=8):              {hor_us:7.1f} us "
          f"({hor_us / ff_us:.1f} x FF)")
    print(f"IM-NDI horizon step (N=50, H=8):              {hor50_us:7.1f} us "
          f"({hor50_us / ff_us:.1f} x FF)")
    print("60 Hz budget: 16667 us per sample")


if __name__ == "__main__":
    main()
