"""Host latency of the vision pipeline per frame set, and how acquisition scales.

    .venv/bin/python benchmarks/bench_track.py [--frames 250] [--repeats 3] [--json FILE]
                                               [--quick]

Renders a morphing (4 mm, 6 rad/s), pitching, heaving wing (synthetic_data) seen by five
2048 x 2048 cameras, then times in this one process:
- tracking mode, object-mode frames (the sparse tiles real IR cameras send) -> wing shape,
  `Tracker.process` per frame set, P50 / P99 of each of `--repeats` passes of `--frames`
  sets (a fresh tracker per pass; the acquiring sets left out), their median over the
  passes reported, with aniposelib's
  `CameraGroup.triangulate` of the same 2-D points (each set's 27 x 5 projected LED
  centres) timed right after each set, so both see the same machine load (aniposelib on
  one numba thread: see peer_group);
- tracking mode, whole 2048 x 2048 grey frames -> wing shape (P50);
- tracking mode, detections -> wing shape (the reconstruction alone);
- acquisition: the full correspondence search (`irtrack.correspond.search.correspond`) over
  cameras 3-12 and markers 27-162 (copies of the wing's layout, shifted), each cell
  timed alternately with aniposelib's triangulation of the same points and cameras.
aniposelib is the test-only peer (scripts/install_peers.sh); without it the ratios are
left out. The goals are ratios to its triangulation in the same run (the machine is
shared: compare ratios, not absolute times across runs): tracking P50 <= 1.35 x and
P99 <= 2.7 x, acquisition of 8 cameras x 54 markers <= 4 x. With more runnable processes than
cores, a sub-millisecond job that another takes the core from waits out its time slice
(milliseconds): the peer's P99 shows the same; the tracker's own CPU time per set
(time.thread_time) is printed beside, free of them.

`--json FILE` writes every figure printed (keys tracking_object_p50_ms,
tracking_object_p99_ms, tracking_grayscale_p50_ms, aniposelib_triangulate_p50_ms,
acquisition_8cams_54markers_ms, scaling, ...; an old FILE is kept as FILE.bak);
scripts/figures.py renders the README's speed table from it.
"""

from __future__ import annotations

import argparse
import gc
import os
import time
from pathlib import Path

import numba
import numpy as np

from irtrack.correspond.search import correspond
from irtrack.io.files import write_json
from irtrack.pipeline.tracker import Tracker
from irtrack.records.file_safety import check_output
from irtrack.records.rig import RigArrays
from synthetic_data.renderer import Renderer
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import (
    WingMotion,
    default_layout,
    led_normals_world,
    marker_positions_world,
)

FPS = 250.0
GOALS = {"tracking_p50": 1.35, "tracking_p99": 2.7, "acquisition_8x54": 4.0}
SCALING_CAMERAS = (3, 4, 5, 6, 8, 10, 12)
SCALING_MARKERS = (27, 54, 81, 108, 135, 162)
# copy c of the wing's layout is shifted by COPY_OFFSETS_MM[c] (chordwise x, down z) [mm]
COPY_OFFSETS_MM = ((0.0, 0.0, 0.0), (45.0, 0.0, -25.0), (-45.0, 0.0, -50.0),
                   (90.0, 0.0, -75.0), (-90.0, 0.0, -100.0), (135.0, 0.0, -125.0))


def pct_ms(times_s, q: float) -> float:
    return float(np.percentile(np.asarray(times_s) * 1e3, q))


def per_pass(passes, q: float) -> float:
    """The median over passes of each pass's q-th percentile [ms]."""
    return float(np.median([pct_ms(p, q) for p in passes]))


def wing_sets(rig, layout, n_sets: int, mode: str, seed: int = 1):
    """Yields (frames, truth) of n_sets consecutive frame sets of the moving wing."""
    motion = WingMotion(pitch_amplitude_deg=0.5, heave_amplitude_mm=1.0)
    renderer = Renderer(rig, seed=seed)
    render = renderer.render_object if mode == "object" else renderer.render_grayscale
    for k in range(n_sets):
        t = k / FPS
        pose = motion.pose_at(t)
        z = 4.0 * np.sin(6.0 * t + np.arange(12) * np.pi / 6)  # the morph scenario's shape
        yield render(k, marker_positions_world(layout, z, pose), led_normals_world(layout, pose))


def peer_group(rig):
    """aniposelib's CameraGroup of the rig, or None when aniposelib is not installed.

    Its triangulate_simple is compiled with numba's parallel=True: on a loaded machine the
    wake-up of its worker threads dominates its time (P50 18-58 ms instead of 0.7-1.1 ms at
    load 15 on two cores), so main() times it on one numba thread (numba.set_num_threads(1),
    as our own kernels run): its fastest and steadiest form, the stricter baseline."""
    try:
        from aniposelib.cameras import CameraGroup
    except ImportError:
        return None
    group = CameraGroup.from_dicts([dict(c.to_dict(), name=c.name) for c in rig])
    group.triangulate(np.zeros((len(rig), 1, 2)) + 1000.0)  # numba compile outside the timing
    return group


def timed_s(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def track_object(rig, layout, sets, repeats: int, group):
    """Per pass (repeats of them, a fresh tracker each) the per-set wall times [s] of
    Tracker.process on object frames (tracking sets only) and of the peer's triangulation
    of the same sets' points; the median stage times [ms] and the labeled fraction."""
    ours, peer, cpu, stages, labeled = [], [], [], [], []
    for _ in range(repeats):
        ours.append([])
        peer.append([])
        cpu.append([])
        tracker = Tracker(rig, layout)
        for k, (frames, truth) in enumerate(sets):
            pixels = np.where(truth.visible[..., None], truth.uv_px, np.nan)
            c0 = time.thread_time()
            t0 = time.perf_counter()
            result = tracker.process(frames, k / FPS)
            dt = time.perf_counter() - t0
            dc = time.thread_time() - c0
            if group is not None:
                peer[-1].append(timed_s(group.triangulate, pixels))
            if result.mode == "track":
                ours[-1].append(dt)
                cpu[-1].append(dc)
                stages.append(result.timing_s)
                labeled.append(float(np.isfinite(result.points_world_mm[:, 0]).mean()))
    stage_ms = {s: float(np.median([t[s] for t in stages]) * 1e3) for s in stages[0]}
    return ours, peer, cpu, stage_ms, float(np.mean(labeled))


def track_grayscale(rig, layout, n_sets: int):
    """Per-set wall times [s] of Tracker.process on whole grey frames rendered on the fly
    (tracking sets only)."""
    tracker = Tracker(rig, layout)
    out = []
    for k, (images, _) in enumerate(wing_sets(rig, layout, n_sets, "grayscale")):
        t0 = time.perf_counter()
        result = tracker.process(images, k / FPS)
        dt = time.perf_counter() - t0
        if result.mode == "track":
            out.append(dt)
    return out


def track_detections(rig, layout, detections, repeats: int):
    """Per-set wall times [s] of Tracker.process on given Detections (tracking sets)."""
    out = []
    for _ in range(repeats):
        tracker = Tracker(rig, layout)
        for k, dets in enumerate(detections):
            t0 = time.perf_counter()
            result = tracker.process(dets, k / FPS)
            dt = time.perf_counter() - t0
            if result.mode == "track":
                out.append(dt)
    return out


def scaling_points(layout, n_markers: int) -> np.ndarray:
    """(n_markers, 3) [mm]: copies of the unmorphed wing's LEDs, COPY_OFFSETS_MM apart."""
    base = marker_positions_world(layout, np.zeros(12))
    copies = -(-n_markers // len(base))
    return np.concatenate([base + COPY_OFFSETS_MM[c] for c in range(copies)])[:n_markers]


def scaling(layout, cameras, markers, repeats: int, rng):
    """correspond() on projected points (+ 0.03 px noise, shuffled per camera) for every
    (cameras, markers) cell, alternating with the peer's triangulation of the same
    pixels; medians [ms]."""
    cells = []
    for n_cams in cameras:
        rig = default_rig(n_cams)
        arrays = RigArrays.from_rig(rig)
        group = peer_group(rig)
        for n in markers:
            X = scaling_points(layout, n)
            pixels = rig.project(X) + rng.normal(0.0, 0.03, (n_cams, n, 2))
            obs = [arrays.undistort_camera(k, pixels[k, rng.permutation(n)])
                   for k in range(n_cams)]
            found = correspond(arrays, obs)  # warm-up, and the count found
            ours, peer = [], []
            for _ in range(repeats):
                ours.append(timed_s(correspond, arrays, obs))
                if group is not None:
                    peer.append(timed_s(group.triangulate, pixels))
            cell = {"cameras": n_cams, "markers": n, "found": len(found),
                    "correspond_ms": pct_ms(ours, 50)}
            if peer:
                cell["aniposelib_triangulate_ms"] = pct_ms(peer, 50)
                cell["ratio"] = cell["correspond_ms"] / cell["aniposelib_triangulate_ms"]
            cells.append(cell)
    return cells


def load_indicator_us() -> float:
    """Time of a tiny numpy operation [us] (~0.4 on an idle core)."""
    a = np.ones(27)
    t0 = time.perf_counter()
    for _ in range(20000):
        a + a  # noqa: B018
    return (time.perf_counter() - t0) / 20000 * 1e6


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=250, help="object-mode frame sets per pass")
    p.add_argument("--repeats", type=int, default=5, help="passes over the frame sets")
    p.add_argument("--grayscale-frames", type=int, default=60,
                   help="whole-frame sets tracked (rendered on the fly)")
    p.add_argument("--scaling-repeats", type=int, default=5, help="timings per scaling cell")
    p.add_argument("--quick", action="store_true",
                   help="a short run (60 sets, 1 pass, a 3-cell scaling table)")
    p.add_argument("--json", type=Path, help="write the figures to this JSON file")
    args = p.parse_args(argv)
    if args.quick:
        args.frames, args.repeats, args.grayscale_frames, args.scaling_repeats = 60, 1, 20, 3
    if args.json is not None:
        check_output(args.json, "benchmark JSON")
    cameras = (3, 5, 8) if args.quick else SCALING_CAMERAS
    markers = (27, 54) if args.quick else SCALING_MARKERS

    numba.set_num_threads(1)  # aniposelib's parallel kernel on one thread (peer_group)
    rig = default_rig(5)
    layout = default_layout()
    group = peer_group(rig)
    t0 = time.perf_counter()
    sets = list(wing_sets(rig, layout, args.frames, "object"))
    print(f"rendered {args.frames} object-mode frame sets of 5 x 2048 x 2048 in"
          f" {time.perf_counter() - t0:.1f} s")
    track_object(rig, layout, sets[:30], 1, group)  # compile / load every kernel (a refresh too)
    gc.collect()
    passes, peer, cpu, stage_ms, labeled = track_object(rig, layout, sets, args.repeats, group)
    ours = [t for p in passes for t in p]
    # the median over the passes of each pass's figures: one pass that met a burst of
    # load elsewhere on the machine does not decide the result
    out = {"tracking_object_p50_ms": per_pass(passes, 50),
           "tracking_object_p99_ms": per_pass(passes, 99),
           "tracking_object_max_ms": pct_ms(ours, 100), "tracking_object_sets": len(ours),
           "tracking_object_passes": len(passes),
           "tracking_object_pass_p50_ms": [pct_ms(p, 50) for p in passes],
           "tracking_object_pass_p99_ms": [pct_ms(p, 99) for p in passes],
           "tracking_object_cpu_p50_ms": per_pass(cpu, 50),
           "tracking_object_cpu_p99_ms": per_pass(cpu, 99),
           "tracking_object_stage_ms": stage_ms, "tracking_object_labeled": labeled}
    if group is not None:
        out["aniposelib_triangulate_p50_ms"] = per_pass(peer, 50)
        out["aniposelib_triangulate_p99_ms"] = per_pass(peer, 99)
    first = Tracker(rig, layout)
    detections = [first.process(frames, k / FPS).detections for k, (frames, _) in
                  enumerate(sets)]
    rec = track_detections(rig, layout, detections, args.repeats)
    out["tracking_detections_p50_ms"] = pct_ms(rec, 50)
    out["tracking_detections_p99_ms"] = pct_ms(rec, 99)
    gray = track_grayscale(rig, layout, args.grayscale_frames)
    out["tracking_grayscale_p50_ms"] = pct_ms(gray, 50)
    out["tracking_grayscale_p99_ms"] = pct_ms(gray, 99)
    out["scaling"] = scaling(layout, cameras, markers, args.scaling_repeats,
                             np.random.default_rng(0))
    cell = [c for c in out["scaling"] if c["cameras"] == 8 and c["markers"] == 54]
    out["acquisition_8cams_54markers_ms"] = cell[0]["correspond_ms"]
    out["load_indicator_us"] = load_indicator_us()
    out["load_average"] = os.getloadavg()[0]
    out["cpu_count"] = os.cpu_count()

    a = out.get("aniposelib_triangulate_p50_ms")

    def vs(ms: float, goal: str | None = None) -> str:
        if a is None:
            return ""
        return f"  {ms / a:5.2f} x aniposelib" + (f" (goal <= {GOALS[goal]})" if goal else "")

    print(f"tracking, object frames -> wing shape: P50 {out['tracking_object_p50_ms']:6.3f} ms"
          f"{vs(out['tracking_object_p50_ms'], 'tracking_p50')}")
    print(f"                                       P99 {out['tracking_object_p99_ms']:6.3f} ms"
          f"{vs(out['tracking_object_p99_ms'], 'tracking_p99')}"
          f"  (medians of {len(passes)} passes; max {out['tracking_object_max_ms']:.2f} ms over"
          f" {len(ours)} sets; labeled {labeled:.4f})")
    print("  per pass: P50 " + " ".join(f"{v:.3f}" for v in out["tracking_object_pass_p50_ms"])
          + " ms, P99 " + " ".join(f"{v:.3f}" for v in out["tracking_object_pass_p99_ms"])
          + " ms")
    print(f"  the tracker's own CPU time per set (time.thread_time: no time slices of other"
          f" processes): P50 {out['tracking_object_cpu_p50_ms']:.3f} ms, P99"
          f" {out['tracking_object_cpu_p99_ms']:.3f} ms")
    print("  per-stage medians [ms]: " + ", ".join(f"{k} {v:.3f}" for k, v in stage_ms.items()))
    if a is not None:
        print(f"aniposelib CameraGroup.triangulate, the same 27 x 5 points: P50 {a:.3f} ms,"
              f" P99 {out['aniposelib_triangulate_p99_ms']:.3f} ms")
    print(f"tracking, detections -> wing shape:    P50 {out['tracking_detections_p50_ms']:6.3f}"
          f" ms  P99 {out['tracking_detections_p99_ms']:6.3f} ms")
    print(f"tracking, grey frames -> wing shape:   P50 {out['tracking_grayscale_p50_ms']:6.3f}"
          f" ms  P99 {out['tracking_grayscale_p99_ms']:6.3f} ms")
    acq = out["acquisition_8cams_54markers_ms"]
    print(f"acquisition, correspondence search 8 cameras x 54 markers: {acq:.3f} ms"
          f"{vs(acq, 'acquisition_8x54')}")
    print("correspondence search [ms] (x aniposelib's triangulation of the same points);"
          " rows: cameras, columns: markers")
    print("cams " + "".join(f"{n:>16d}" for n in markers))
    for n_cams in cameras:
        row = [c for c in out["scaling"] if c["cameras"] == n_cams]
        print(f"{n_cams:4d} " + "".join(
            f"{c['correspond_ms']:8.2f}" + (f" ({c['ratio']:4.1f})" if "ratio" in c else " " * 7)
            for c in row))
    print(f"machine: {out['cpu_count']} cores, load average {out['load_average']:.1f},"
          f" {out['load_indicator_us']:.2f} us per tiny numpy op (~0.4 on an idle core)")
    if args.json is not None:
        old = write_json(args.json, out, "benchmark JSON")
        print(f"wrote {args.json}" + (f" (the old file kept as {old})" if old else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
