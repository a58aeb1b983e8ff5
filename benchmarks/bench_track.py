"""Host latency of the vision pipeline per five-camera 2048 x 2048 frame set.

    .venv/bin/python benchmarks/bench_track.py [--frames 120] [--cameras 5]

Renders a morphing (4 mm, 6 rad/s), pitching, heaving wing (synthetic_data) in
memory, then times in this one process:
- tracking mode, images -> wing shape (windows around the predictions);
- tracking mode, detections -> wing shape (reconstruction alone);
- full acquisition mode (full-frame detection, correspondence search, labeling);
- triangulation of the same 2-D points: ours (reweighted DLT and the pure SVD DLT)
  against aniposelib's CameraGroup.triangulate (test-only peer; skipped if absent).
Prints medians / P99 and ratios. Goal (issue 4): tracking images -> wing shape
P50 <= 1.0 ms, P99 <= 2.0 ms (Braid, Rust, reports 0.98 / 1.20 ms for five cameras).
The machine is shared: compare ratios within one run, not absolute numbers across runs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from irtrack.pipeline import Tracker
from irtrack.triangulation import RigArrays, dlt_svd, triangulate
from synthetic_data.renderer import Renderer
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import (
    WingMotion,
    default_layout,
    led_normals_world,
    marker_positions_world,
)

FPS = 250.0


def percentiles_ms(times_s) -> tuple[float, float]:
    t = np.asarray(times_s) * 1e3
    return float(np.percentile(t, 50)), float(np.percentile(t, 99))


def timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=120, help="frame sets rendered and tracked")
    p.add_argument("--cameras", type=int, default=5)
    args = p.parse_args(argv)

    rig = default_rig(args.cameras)
    layout = default_layout()
    motion = WingMotion(pitch_amplitude_deg=0.5, heave_amplitude_mm=1.0)
    renderer = Renderer(rig, seed=1)
    t0 = time.perf_counter()
    frames = []
    for k in range(args.frames):
        t = k / FPS
        pose = motion.pose_at(t)
        z = 4.0 * np.sin(6.0 * t + np.arange(12) * np.pi / 6)  # the morph scenario's shape
        images, _ = renderer.render_grayscale(
            k, marker_positions_world(layout, z, pose), led_normals_world(layout, pose))
        frames.append(dict(zip(rig.names, images, strict=True)))
    print(f"rendered {args.frames} frame sets of {args.cameras} x 2048 x 2048 in"
          f" {time.perf_counter() - t0:.1f} s")

    # tracking mode, images -> wing shape
    tracker = Tracker(rig, layout)
    results = []
    for k, fs in enumerate(frames):
        t0 = time.perf_counter()
        results.append(tracker.process(fs, k / FPS))
        results[-1].timing_s["wall"] = time.perf_counter() - t0
    track = [r for r in results if r.mode == "track"]
    img_p50, img_p99 = percentiles_ms([r.timing_s["wall"] for r in track])
    stage = {s: float(np.median([r.timing_s[s] for r in track]) * 1e3)
             for s in track[0].timing_s if s not in ("wall", "total")}
    labeled = float(np.mean([np.isfinite(r.points_world_mm[:, 0]).mean() for r in results]))

    # tracking mode, detections -> wing shape (the same blobs)
    dets = [r.detections for r in results]
    tracker2 = Tracker(rig, layout)
    rec = []
    for k, d in enumerate(dets):
        t0 = time.perf_counter()
        r = tracker2.process(d, k / FPS)
        if r.mode == "track":
            rec.append(time.perf_counter() - t0)
    rec_p50, rec_p99 = percentiles_ms(rec)

    # acquisition mode: every frame set from scratch
    n_acq = min(20, len(frames))
    acq = []
    for k in range(n_acq):
        t = Tracker(rig, layout)
        t0 = time.perf_counter()
        t.process(frames[k], k / FPS)
        acq.append(time.perf_counter() - t0)
    acq_p50, _ = percentiles_ms(acq)
    acq_rec = []
    for k in range(n_acq):
        t = Tracker(rig, layout)
        t0 = time.perf_counter()
        t.process(dets[k], k / FPS)
        acq_rec.append(time.perf_counter() - t0)
    acq_rec_p50, _ = percentiles_ms(acq_rec)

    # triangulation of the same 2-D points: ours vs aniposelib
    ra = RigArrays.from_rig(rig)
    pixels = np.stack([rig.project(r.points_world_mm) for r in results[:1]])[0]
    normalised = ra.undistort(pixels)
    ours = timed(lambda: triangulate(ra, ra.undistort(pixels)), 200)
    ours_svd = timed(lambda: dlt_svd(ra.undistort(pixels), ra.extrinsics), 200)
    print(f"tracking, images -> wing shape:      P50 {img_p50:7.3f} ms  P99 {img_p99:7.3f} ms"
          f"  (goal 1.0 / 2.0; Braid 0.98 / 1.20)  labeled {labeled:.4f}")
    print("  per-stage medians [ms]: " + ", ".join(f"{k} {v:.3f}" for k, v in stage.items()))
    print(f"tracking, detections -> wing shape:  P50 {rec_p50:7.3f} ms  P99 {rec_p99:7.3f} ms")
    print(f"acquisition, images -> wing shape:   P50 {acq_p50:7.3f} ms"
          f"  ({acq_p50 / img_p50:.1f} x tracking)")
    print(f"acquisition, detections -> shape:    P50 {acq_rec_p50:7.3f} ms")
    o50, _ = percentiles_ms(ours)
    s50, _ = percentiles_ms(ours_svd)
    line = (f"triangulate {pixels.shape[1]} points x {len(rig)} views (undistort included):"
            f" ours {o50 * 1e3:.0f} us, ours SVD-DLT {s50 * 1e3:.0f} us")
    try:
        from aniposelib.cameras import CameraGroup

        group = CameraGroup.from_dicts([dict(c.to_dict(), name=c.name) for c in rig])
        group.triangulate(pixels)  # numba compile outside the timing
        theirs = timed(lambda: group.triangulate(pixels), 50)
        a50, _ = percentiles_ms(theirs)
        diff = np.nanmax(np.abs(group.triangulate(pixels) - dlt_svd(normalised, ra.extrinsics)))
        line += (f", aniposelib {a50 * 1e3:.0f} us -> ours is {a50 / o50:.1f} x faster;"
                 f" max |ours SVD - aniposelib| {diff:.1e} mm")
    except ImportError:
        line += "; aniposelib not installed (scripts/install_peers.sh)"
    print(line)

    # acquisition correspondence cost as cameras and markers grow (projected truth)
    from irtrack.correspond import correspond

    rng = np.random.default_rng(0)
    base = marker_positions_world(layout, np.zeros(12))
    cells = []
    for n_cams in (3, 5, 8):
        rig_n = RigArrays.from_rig(default_rig(n_cams))
        for copies in (1, 2):
            X = np.concatenate([base + [0.0, 0.0, -40.0 * c] for c in range(copies)])
            px = rig_n.project(X) + rng.normal(0, 0.03, (n_cams, len(X), 2))
            obs = [rig_n.undistort_camera(k, px[k, rng.permutation(len(X))])
                   for k in range(n_cams)]
            found = correspond(rig_n, obs)
            t50, _ = percentiles_ms(timed(lambda r=rig_n, o=obs: correspond(r, o), 5))
            cells.append(f"{n_cams} cams x {len(X)} markers {t50:.1f} ms ({len(found)} found)")
    print("correspondence search (acquisition): " + "; ".join(cells))
    a = np.ones(27)
    t0 = time.perf_counter()
    for _ in range(100000):
        a + a  # noqa: B018
    print(f"machine load indicator: {(time.perf_counter() - t0) * 10:.2f} us per tiny numpy op"
          " (~0.4 on an idle core)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
