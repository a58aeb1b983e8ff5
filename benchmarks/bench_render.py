"""Renderer speed: grayscale ms per 2048 x 2048 frame, object mode ms per 5-camera set.

Goals: grayscale <= 15 ms per frame, object mode <= 0.5 ms per five-camera
frame set, 27 LEDs (default: no guard ring; also printed with the guard ring).
Baselines measured in the same process, so the ratios survive a busy machine: one 4 MB
frame copy (np.copyto) and one full-frame standard-normal draw (what a naive renderer
would pay per frame).

    .venv/bin/python benchmarks/bench_render.py [--repeats N]

To compare two versions of the renderer, run each tree's own script in turn, several
times, and compare medians: ``git archive <commit> | tar -x -C /tmp/other`` then
``cd /tmp/other && PYTHONPATH=/tmp/other python benchmarks/bench_render.py``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from synthetic_data.renderer import Renderer
from synthetic_data.sensor_model import SensorModel
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import (
    WingMotion,
    default_layout,
    led_normals_world,
    marker_positions_world,
)

BEST = {}


def median_s(fn, repeats: int) -> float:
    """Median wall time of fn(i) [s]; the fastest run goes to BEST[fn]."""
    fn(0)  # warm up
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        fn(i + 1)
        times.append(time.perf_counter() - t0)
    BEST[fn] = float(np.min(times))
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()
    rig = default_rig(5, (2048, 2048))
    layout = default_layout()
    renderer = Renderer(rig, SensorModel(), seed=0)
    points = marker_positions_world(layout, np.zeros(12))
    normals = led_normals_world(layout)
    motion = WingMotion(heave_amplitude_mm=1.5, heave_frequency_hz=12.0)
    blurred = np.stack([marker_positions_world(layout, np.zeros(12), motion.pose_at(t))
                        for t in np.linspace(0.0, 0.02, 4)])  # 4 sub-steps, ~0.5 px streaks

    src = np.zeros((2048, 2048), np.uint8)
    dst = np.empty_like(src)
    rng = np.random.default_rng(0)
    copy_s = median_s(lambda i: np.copyto(dst, src), args.repeats)
    normal_s = median_s(lambda i: rng.standard_normal((2048, 2048), dtype=np.float32),
                        max(args.repeats // 10, 5))
    gray = lambda i: renderer.render_grayscale(i, points, normals)  # noqa: E731
    gray_s = median_s(gray, max(args.repeats // 10, 10)) / len(rig)
    obj = lambda i: renderer.render_object(i, points, normals)  # noqa: E731
    obj_s = median_s(obj, args.repeats)
    obj_blur_s = median_s(lambda i: renderer.render_object(i, blurred, normals), args.repeats)
    truth_s = median_s(lambda i: renderer.truth(points, normals), args.repeats)
    guarded = Renderer(rig, SensorModel(object_guard_ring=True), seed=0)
    obj_ring = lambda i: guarded.render_object(i, points, normals)  # noqa: E731
    obj_ring_s = median_s(obj_ring, args.repeats)

    print(f"baseline: 4 MB frame copy {copy_s * 1e3:.3f} ms; full-frame standard_normal"
          f" {normal_s * 1e3:.1f} ms")
    print(f"grayscale: {gray_s * 1e3:.2f} ms per 2048x2048 frame (goal <= 15 ms)"
          f" = {gray_s / copy_s:.1f} frame copies, {gray_s / normal_s:.3f} x standard_normal"
          f" (fastest {BEST[gray] * 1e3 / len(rig):.2f} ms)")
    print(f"object mode: {obj_s * 1e3:.3f} ms per 5-camera set, 27 LEDs (goal <= 0.5 ms)"
          f" = {obj_s / copy_s:.2f} frame copies (fastest run {BEST[obj] * 1e3:.3f} ms);"
          " with 4-step motion blur"
          f" {obj_blur_s * 1e3:.3f} ms; projection + photometry alone {truth_s * 1e3:.3f} ms")
    print(f"  object mode with the guard ring {obj_ring_s * 1e3:.3f} ms (fastest"
          f" {BEST[obj_ring] * 1e3:.3f} ms); ratio with / without {obj_ring_s / obj_s:.3f}")
    for name, rend in (("with the guard ring", guarded), ("without", renderer)):
        n_tiles = sum(len(f.tiles) for f in rend.render_object(0, points, normals)[0])
        print(f"object mode {name} sends {n_tiles} tiles of 8x8 px per set"
              f" ({n_tiles * 64 / (5 * 2048 * 2048) * 100:.3f} % of the pixels)")


if __name__ == "__main__":
    main()
