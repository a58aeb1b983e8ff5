"""Host time of one whole-wing controller step (12 servos, 12 stations), goal P99 <= 0.5 ms
for the multivariable IM-NDI.

    .venv/bin/python benchmarks/bench_whole_wing.py [--steps 3000] [--rounds 1]
        [--controllers multivariable,decentralised,ff] [--json FILE]

Times ``step`` of the whole wing's controllers (irtrack.closedloop.wing.controllers, as
irtrack-run --whole-wing builds them: the multivariable law with its backlash inverse, the
six decentralised single-module laws, FF) on a linear stand-in of the wing (a first-order lag
per station with the strong-skin plant's static map), past the warm-up, with the 60 Hz link's
sample of reference preview; each step timed with perf_counter, after 200 steps of warm-up
of the caches. Prints P50, P99 and the maximum per controller, the multivariable law's P99
against the 0.5 ms goal, and the mean CPU time per step of the pass (time.thread_time, the
stand-in's arithmetic included: free of another process taking the core). BLAS on one
thread (a controller step is single-threaded). `--rounds N` times N passes of each
controller, round by round (the controllers take turns, so they share the host's load), and
reports the median over the passes of each figure (on a shared host one pass's P50 moves by
half between runs). `--json FILE` writes the figures, with each pass's under "passes" (an
old FILE kept as FILE.bak).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # a controller step is single-threaded

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from irtrack.closedloop.wing.controllers import WING_CONTROLLERS  # noqa: E402
from irtrack.closedloop.wing.identify import WingIdentification  # noqa: E402
from irtrack.io.files import write_json
from irtrack.records.file_safety import check_output  # noqa: E402
from synthetic_data.plant import STRONG_SKIN_TOML, PlantParams, kinematic_matrix  # noqa: E402

GOAL_P99_MS = 0.5
HORIZON = 8


def _time_steps(ctrl, k_mm_per_deg, steps: int) -> tuple[np.ndarray, float]:
    """Wall seconds of each of ``steps`` steps after 200 unrecorded ones, and the mean CPU
    seconds per step over all of them (thread_time read once per pass: on some hosts one
    read costs more than a step)."""
    rng = np.random.default_rng(0)
    y = np.zeros(12)
    phase = np.arange(12) * np.pi / 6
    wall = np.empty(steps)
    cpu0 = None
    for i in range(-200 - 240, steps):  # 240: past the warm-up (180 samples)
        t = i / 60.0
        ref = 3.0 * np.sin(3.0 * t - phase)
        preview = 3.0 * np.sin(3.0 * (t + np.arange(HORIZON + 1)[:, None] / 60.0) - phase)
        meas = y + rng.normal(0.0, 0.05, 12)
        if i == 0:
            cpu0 = time.thread_time()
        w0 = time.perf_counter()
        u = ctrl.step(meas, ref, preview)
        w1 = time.perf_counter()
        if i >= 0:
            wall[i] = w1 - w0
        y = 0.7 * y + 0.3 * (k_mm_per_deg @ u)
    return wall, (time.thread_time() - cpu0) / steps


def _figures(wall: np.ndarray, cpu: float) -> dict:
    """P50, P99, maximum (ms) of one pass's wall times (s) and its mean CPU time (s)."""
    return {"p50_ms": 1e3 * float(np.percentile(wall, 50)),
            "p99_ms": 1e3 * float(np.percentile(wall, 99)),
            "max_ms": 1e3 * float(wall.max()),
            "cpu_mean_ms_incl_driver": 1e3 * cpu}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="timed steps per pass")
    parser.add_argument("--rounds", type=int, default=1,
                        help="passes per controller, round by round (figures: their median)")
    parser.add_argument("--controllers", default="multivariable,decentralised,ff",
                        help="comma-separated controllers to time, of "
                        + ", ".join(WING_CONTROLLERS))
    parser.add_argument("--json", help="write the figures to this JSON file")
    args = parser.parse_args(argv)
    names = args.controllers.split(",")
    unknown = [n for n in names if n not in WING_CONTROLLERS]
    if args.steps < 1 or args.rounds < 1 or unknown:
        parser.error(f"--steps {args.steps}, --rounds {args.rounds}, --controllers"
                     f" {args.controllers}: expected counts >= 1 and controllers of"
                     f" {', '.join(WING_CONTROLLERS)}")
    if args.json:
        check_output(args.json, "--json")
    params = PlantParams.from_toml(STRONG_SKIN_TOML)
    k = kinematic_matrix(params)
    ident = WingIdentification("bench", k, np.zeros(12), np.full(12, 6.0), 0.0)
    out = {"steps": args.steps, "rounds": args.rounds, "goal_multivariable_p99_ms": GOAL_P99_MS,
           "controllers": {}}
    passes = {name: [] for name in names}
    for _ in range(args.rounds):
        for name in names:
            passes[name].append(_figures(*_time_steps(WING_CONTROLLERS[name](params, ident, 0),
                                                      k, args.steps)))
    for name in names:
        fig = {key: float(np.median([f[key] for f in passes[name]])) for key in passes[name][0]}
        out["controllers"][name] = {**fig, "passes": passes[name]}
        print(f"{name:14s} step P50 {fig['p50_ms']:.3f} ms  P99 {fig['p99_ms']:.3f} ms  max"
              f" {fig['max_ms']:.3f} ms  (CPU per step with the driver"
              f" {fig['cpu_mean_ms_incl_driver']:.3f} ms)"
              + (f"  median of {args.rounds} passes" if args.rounds > 1 else ""))
    if "multivariable" in names:
        mv = out["controllers"]["multivariable"]
        out["multivariable_p99_within_goal"] = mv["p99_ms"] <= GOAL_P99_MS
        print(f"multivariable P99 {mv['p99_ms']:.3f} ms against the goal {GOAL_P99_MS} ms: "
              f"{'met' if out['multivariable_p99_within_goal'] else 'NOT met'} (60 Hz link:"
              " 16.7 ms per sample)")
    if args.json:
        write_json(args.json, out, "--json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
