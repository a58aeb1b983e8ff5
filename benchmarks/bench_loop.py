"""Real-time factor of the closed loop through the cameras.

The SPEC scenario (IM-NDI, omega 3 rad/s, A 4 mm, disturbance in the middle third),
five 2048 x 2048 cameras at 250 FPS in object mode, the 60 Hz link, the plant at
1.5 kHz: simulated seconds per wall second, with recording off and on, the host
measuring the newest frame per link tick (default) or every frame, and the same
loop with the measurement model (no cameras) as the in-process baseline; and the host
latency images -> z per frame set (P50, P99, their ratio; the CPU time of the span's P99
beside it: what the wall clock adds to it is time waiting for a CPU other processes held).
Goals: RTF >= 2 with recording off (30 s simulated in <= 15 s wall); host P99 <= 2 x P50
(issue 12).

    .venv/bin/python benchmarks/bench_loop.py [--duration-s 30] [--repeats 1]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from irtrack.closedloop.experiments.cases import run_case
from irtrack.closedloop.experiments.runner import run_vision_case
from irtrack.closedloop.experiments.scenario import Scenario


def scenario(duration_s: float, sensor: str, frames: str = "auto") -> Scenario:
    third = duration_s / 3
    return Scenario(controller="imndi", omega_rad_s=3.0, duration_s=duration_s,
                    sensor=sensor, disturbed=True, disturbance_on_s=third,
                    disturbance_off_s=2 * third, frames=frames)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--duration-s", type=float, default=30.0)
    p.add_argument("--repeats", type=int, default=1)
    args = p.parse_args()
    print(f"closed loop, {args.duration_s:g} s simulated, load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    run_case(scenario(args.duration_s, "model"))  # warm the compiled kernels
    base = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        run_case(scenario(args.duration_s, "model"))
        base.append(args.duration_s / (time.perf_counter() - t0))
    rows = []
    cases = (("vision newest, no rrd", "newest", False), ("vision newest, rrd", "newest", True),
             ("vision every, no rrd", "every", False))
    for label, frames, record in cases:
        keys = ("rtf", "render_ms_p50", "latency_ms_p50", "latency_ms_p99", "latency_cpu_ms_p99")
        runs = []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as d:
                rrd = Path(d) / "run.rrd" if record else None
                fig, vis, result, _ = run_vision_case(
                    scenario(args.duration_s, "vision", frames), rrd=rrd)
            runs.append([getattr(vis, k) for k in keys])
        rows.append((label, *np.median(runs, axis=0)))
        if label == cases[0][0]:
            first = (vis, fig)
    print(f"{'loop (medians)':<24}{'RTF':>7}{'render ms':>11}{'host P50 ms':>13}"
          f"{'P99 ms':>8}{'P99/P50':>9}{'CPU P99 ms':>12}{'RTF vs model':>14}")
    b = float(np.median(base))
    print(f"{'measurement model':<24}{b:>7.2f}{'-':>11}{'-':>13}{'-':>8}{'-':>9}{'-':>12}"
          f"{1.0:>14.2f}")
    for label, rtf, render_ms, p50, p99, cpu99 in rows:
        print(f"{label:<24}{rtf:>7.2f}{render_ms:>11.2f}{p50:>13.2f}{p99:>8.2f}"
              f"{p99 / p50:>9.2f}{cpu99:>12.2f}{rtf / b:>14.3f}")
    vis, fig = first
    print(f"goal RTF >= 2 (recording off): {'met' if rows[0][1] >= 2 else 'NOT met'}; "
          f"goal host P99 <= 2 x P50: {'met' if all(r[4] <= 2 * r[3] for r in rows) else 'NOT met'}"
          f"; vision z error {vis.measurement_rms_error_mm:.4f} mm RMS, tracking RMS "
          f"{fig.rms_mm:.3f} mm")


if __name__ == "__main__":
    main()
