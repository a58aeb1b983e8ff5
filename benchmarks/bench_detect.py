"""Benchmark of marker detection: medians per frame, single thread.

Prints, on renderer frames of the default 5-camera 2048 x 2048 rig and wing:
- full-frame detection per 2048 x 2048 frame (`detect_image`), goal <= 2 ms;
- the plain pipeline cv2.threshold + 3 x 3 opening + connectedComponentsWithStats
  (+ its centroids) on the same frames, and the ratio;
- its pieces (threshold, findNonZero, findContours, 16-bit label CC) for reference;
- tracking mode per five-camera frame set with 27 LEDs (`detect_windows`), goal
  <= 0.3 ms, and the ratio to full-frame detection of the same set;
- object mode per five-camera frame set (`detect_object_frame`);
- the compiled full search of object frames (`irtrack.detect.tiles.tile_search`) vs
  `detect_object_frame`;
- tracking mode on object-mode tiles per five-camera set of 27 LEDs
  (`irtrack.detect.tiles.tile_windows.detect_tile_windows`), goal <= 0.4 ms, vs the full
  object-frame search and vs tiles pasted into a canvas + `detect_windows` (the
  Tracker's object_frames="windows" mode) in the same process, and its centroid RMS vs
  truth (goal ~0.019 px); ObjectWindowTracker with and without its warm start; the
  window kernel on one thread and on two, called every 2 ms;
- the Tracker's detect stage and whole `process` per set over the moving wing, per
  object_frames mode ("tile_windows" default, "windows", "tiles");
- the closed loop's sensor step (render_object + Tracker.process, every 4th frame of
  the moving wing) with and without the object-mode guard ring
  (SensorModel.object_guard_ring), in the same process: render, detect, render + track
  medians, their ratio, z RMS, tiles sent.

Run: .venv/bin/python benchmarks/bench_detect.py [--repeats N]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from irtrack.detect.centroid import centroid_crb_px
from irtrack.detect.full_frame import detect_image
from irtrack.detect.levels import DetectorConfig, estimate_levels
from irtrack.detect.object_frame import detect_object_frame, object_frame_levels
from irtrack.detect.tiles.tile_search import search_object_frames
from irtrack.detect.tiles.tile_set import tile_set
from irtrack.detect.tiles.tile_windows import ObjectWindowTracker, detect_tile_windows
from irtrack.detect.windows import FOUND, detect_windows
from irtrack.pipeline.tracker import Tracker, TrackerConfig
from synthetic_data import wing
from synthetic_data.renderer import Renderer
from synthetic_data.sensor_model import SensorModel
from synthetic_data.smartx_rig import default_rig

TIMES: dict[str, float] = {}


def median_s(fn, repeats: int, name: str | None = None) -> float:
    """Median wall time of fn() [s] over `repeats` calls (after one warm-up call); the
    minimum is kept in TIMES[name] (closer to an unloaded machine)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    if name:
        TIMES[name] = float(np.min(times))
    return float(np.median(times))


def accuracy(renderer, rig, points, normals, n_frames: int = 4):
    """2-D RMS centroid error of isolated (> 15 px apart) visible blobs [px], the
    Cramer-Rao RMS bound of the same blobs [px], recall and false detections."""
    errs, bounds, n_miss, n_false, n_true = [], [], 0, 0, 0
    s = renderer.sensor
    for frame in range(n_frames):
        images, truth = renderer.render_grayscale(frame, points, normals)
        for c, img in enumerate(images):
            det = detect_image(img, rig.names[c])
            t = truth.uv_px[c][truth.visible[c]]
            dd = np.linalg.norm(t[:, None] - t[None], axis=2) + 1e9 * np.eye(len(t))
            iso = dd.min(axis=1) > 15
            d = np.linalg.norm(t[iso][:, None] - det.uv_px[None], axis=2).min(axis=1)
            errs += list(d[d < 1.0])
            n_miss += int((d >= 1.0).sum())
            n_true += int(iso.sum())
            sigma = truth.sigma_px[c][truth.visible[c]][iso]
            flux = truth.flux_dn[c][truth.visible[c]][iso]
            bounds += list(centroid_crb_px(sigma, flux / (2 * np.pi * sigma**2),
                                           s.read_noise_dn, s.gain_dn_per_electron))
            all_t = truth.uv_px[c]
            n_false += int((np.linalg.norm(det.uv_px[:, None] - all_t[None], axis=2)
                            .min(axis=1) > 3.0).sum())
    rms = float(np.sqrt(np.mean(np.square(errs))))
    bound = float(np.sqrt(2.0 * np.mean(np.square(bounds))))
    return rms, bound, 1.0 - n_miss / n_true, n_false / (n_frames * len(rig.names))


def sensor_step(rig, layout, n_frames: int = 2000) -> None:
    """The closed loop's sensor step with / without the guard ring, interleaved."""
    motion = wing.WingMotion(0.3, 0.7, 0.4, 11.0)
    runs = {g: (Renderer(rig, SensorModel(object_guard_ring=g), seed=1), Tracker(rig, layout),
                []) for g in (True, False)}
    for f in range(0, n_frames, 4):
        t = f / 250.0
        z = 4.0 * np.sin(3.0 * t + np.arange(12))
        pose = motion.pose_at(t)
        x = wing.marker_positions_world(layout, z, pose)
        n = wing.led_normals_world(layout, pose)
        for renderer, tracker, rows in runs.values():
            t0 = time.perf_counter()
            frames, _ = renderer.render_object(f, x, n)
            t1 = time.perf_counter()
            res = tracker.process(frames, t)
            t2 = time.perf_counter()
            rows.append((t1 - t0, res.timing_s["detect"], t2 - t0,
                         np.sqrt(np.nanmean((res.z_mm - z) ** 2)),
                         sum(len(fr.tiles) for fr in frames)))
    med = {g: np.median(np.array(rows[10:]), axis=0) for g, (_, _, rows) in runs.items()}
    for g, (render_s, detect_s, step_s, z_rms, n_tiles) in med.items():
        print(f"  sensor step, guard ring {'on ' if g else 'off'}: render {1e3 * render_s:.3f} ms"
              f" + detect {1e3 * detect_s:.3f} ms; render + track {1e3 * step_s:.3f} ms per set;"
              f" z RMS {z_rms:.4f} mm; {n_tiles:.0f} tiles")
    print(f"  guard ring on / off: render + track {med[True][2] / med[False][2]:.3f}, detect"
          f" {med[True][1] / med[False][1]:.3f}, render {med[True][0] / med[False][0]:.3f}"
          f" ({(n_frames - 40) // 4} sets, medians)")


def tile_windows(rig, layout, repeats: int) -> None:
    """Tracking on object-mode tiles: kernel time per set, accuracy, Tracker per mode."""
    renderer = Renderer(rig, seed=1)  # default: lit tiles only
    guarded = Renderer(rig, SensorModel(object_guard_ring=True), seed=1)
    motion = wing.WingMotion(0.3, 0.7, 0.4, 11.0)

    def frame_set(f, rend=renderer):
        t = f / 250.0
        z = 4.0 * np.sin(3.0 * t + np.arange(12))
        pose = motion.pose_at(t)
        x = wing.marker_positions_world(layout, z, pose)
        frames, truth = rend.render_object(f, x, wing.led_normals_world(layout, pose))
        return frames, truth, z, x

    frames, truth, _, _ = frame_set(0)
    levels = [object_frame_levels(fr) for fr in frames]
    pred = truth.uv_px + np.random.default_rng(0).normal(0.0, 0.7, truth.uv_px.shape)
    pred[~truth.visible] = np.nan
    t_tw = median_s(lambda: detect_tile_windows(frames, pred, levels), 20 * repeats, "tw")
    ring_frames = frame_set(0, guarded)[0]
    t_ring = median_s(lambda: detect_tile_windows(ring_frames, pred, levels), 20 * repeats,
                      "ring")
    canvases = [fr.to_image() for fr in frames]
    t_canvas = median_s(lambda: detect_windows(canvases, pred, levels), 5 * repeats)
    t_full = median_s(lambda: [detect_object_frame(fr, None, lv)
                               for fr, lv in zip(frames, levels, strict=True)], repeats)
    print(f"tile windows detect_tile_windows {1e3 * t_tw:6.3f} ms / {len(frames)}-camera set of"
          f" {pred.shape[1]} LEDs (goal <= 0.4 ms; fastest {1e3 * TIMES['tw']:.3f} ms); vs"
          f" detect_windows on a pasted canvas {1e3 * t_canvas:.3f} ms (ratio"
          f" {t_tw / t_canvas:.3f}), vs full object-frame search {1e3 * t_full:.3f} ms (ratio"
          f" {t_tw / t_full:.4f})")
    print(f"  on frames with the guard ring (no imputation needed) {1e3 * t_ring:.3f} ms"
          f" (fastest {1e3 * TIMES['ring']:.3f} ms), ratio with / without {t_ring / t_tw:.3f}")
    for name, rend in (("guard ring", guarded), ("no guard ring", renderer)):
        errs = []
        for f in range(20):
            frames, truth, _, _ = frame_set(f, rend)
            win = detect_tile_windows(frames, truth.uv_px + 0.3, levels)
            ok = win.status == FOUND
            errs += list(np.linalg.norm(win.uv_px[ok] - truth.uv_px[ok], axis=1))
        print(f"  tile-window centroid RMS vs truth, {name}:"
              f" {np.sqrt(np.mean(np.square(errs))):.4f} px (2-D, {len(errs)} blobs, 20 sets)")
    n_sets = 250
    data = [frame_set(f) for f in range(n_sets)]
    warm_and_threads(rig, data)
    for mode in ("tile_windows", "windows", "tiles"):
        tracker = Tracker(rig, layout, TrackerConfig(object_frames=mode))
        det, tot, dz, dx = [], [], [], []
        for f, (frames, _, z, x) in enumerate(data):
            if mode == "tiles" and f >= 60:
                break
            t0 = time.perf_counter()
            res = tracker.process(frames, f / 250.0)
            dt = time.perf_counter() - t0
            if f >= 10:  # after acquisition and compilation
                det.append(res.timing_s["detect"])
                tot.append(dt)
                dz.append(res.z_mm - z)
                dx.append(res.points_world_mm - x)
        det, tot = 1e3 * np.array(det), 1e3 * np.array(tot)
        dz, dx = np.array(dz), np.array(dx)
        print(f"  Tracker object_frames={mode!r:15s} detect median {np.median(det):6.3f} P99"
              f" {np.percentile(det, 99):6.3f} ms; process median {np.median(tot):6.3f} P99"
              f" {np.percentile(tot, 99):6.3f} ms; z RMS {np.sqrt(np.nanmean(dz**2)):.4f} mm;"
              f" 3-D RMS {np.sqrt(np.nanmean(np.sum(dx**2, axis=2))):.4f} mm ({len(det)} sets)")


def warm_and_threads(rig, data) -> None:
    """ObjectWindowTracker over the moving wing (predictions = truth + N(0, 0.3 px)): with
    the warm start (one centroid pass from the last set's blob models) against cold
    windows (three passes), centroid RMS vs truth and time per set; then the window
    kernel on one thread and on two, called every 2 ms (between frame sets the worker
    threads sleep and must be woken)."""
    rng = np.random.default_rng(3)
    preds = [truth.uv_px + rng.normal(0.0, 0.3, truth.uv_px.shape) for _, truth, _, _ in data]
    for warm in (True, False):
        trk = ObjectWindowTracker(list(rig.names), DetectorConfig(), warm_start=warm)
        errs, times = [], []
        for f, (frames, truth, _, _) in enumerate(data):
            t0 = time.perf_counter()
            step = trk.step(frames, None if f == 0 else preds[f])
            dt = time.perf_counter() - t0
            if f >= 10 and step.windows is not None:
                ok = step.windows.status == FOUND
                errs += list(np.linalg.norm(step.windows.uv_px[ok] - truth.uv_px[ok], axis=1))
                times.append(dt)
        print(f"  ObjectWindowTracker warm_start={warm!s:5s}: centroid RMS vs truth"
              f" {np.sqrt(np.mean(np.square(errs))):.4f} px, step median"
              f" {1e3 * np.median(times):.3f} ms ({len(times)} sets)")
    frames, truth, _, _ = data[0]
    levels = [object_frame_levels(fr) for fr in frames]
    for threads in (1, 2):
        times = []
        for _ in range(200):
            t0 = time.perf_counter()
            detect_tile_windows(frames, truth.uv_px, levels, threads=threads)
            times.append(time.perf_counter() - t0)
            time.sleep(0.002)
        t = 1e3 * np.array(times[10:])
        print(f"  detect_tile_windows threads={threads}, one call every 2 ms: median"
              f" {np.median(t):.3f} ms, P99 {np.percentile(t, 99):.3f} ms")


def plain_cc(image: np.ndarray, threshold: float):
    """Baseline: threshold, 3 x 3 opening, connectedComponentsWithStats -> centroids."""
    _, mask = cv2.threshold(image, threshold, 255, cv2.THRESH_BINARY)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    return centroids[1:], stats[1:]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    rig = default_rig()
    renderer = Renderer(rig, seed=7)
    layout = wing.default_layout()
    points = wing.marker_positions_world(layout, np.zeros(12), wing.BASELINE_POSE)
    normals = wing.led_normals_world(layout)
    images, truth = renderer.render_grayscale(0, points, normals)
    objects, _ = renderer.render_object(0, points, normals)
    cfg = DetectorConfig()
    levels = [estimate_levels(img, cfg) for img in images]
    n_leds = int(truth.visible.sum())
    r = args.repeats

    def full_set():
        return [detect_image(img, cam, cfg) for img, cam in zip(images, rig.names, strict=True)]

    def baseline_set():
        return [plain_cc(img, lv.threshold_dn) for img, lv in zip(images, levels, strict=True)]

    t_full = median_s(full_set, r, "full") / len(images)
    t_base = median_s(baseline_set, r, "base") / len(images)
    img0 = images[0]
    _, mask0 = cv2.threshold(img0, levels[0].threshold_dn, 255, cv2.THRESH_BINARY)
    pieces = {
        "cv2.threshold": lambda: cv2.threshold(img0, levels[0].threshold_dn, 255,
                                               cv2.THRESH_BINARY),
        "cv2.findNonZero": lambda: cv2.findNonZero(mask0),
        "cv2.findContours (external)": lambda: cv2.findContours(
            mask0, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE),
        "cv2.connectedComponents 16-bit labels": lambda: cv2.connectedComponents(
            mask0, connectivity=8, ltype=cv2.CV_16U),
    }
    print(f"frames: {len(images)} cameras, {img0.shape[1]} x {img0.shape[0]} px, "
          f"{n_leds} visible LED blobs; single thread; median of {r}")
    print(f"full-frame detect_image        {1e3 * t_full:8.3f} ms / frame   (goal <= 2 ms)")
    print(f"baseline threshold+open+CCstats {1e3 * t_base:7.3f} ms / frame   "
          f"ratio detect/baseline = {t_full / t_base:.3f}")
    for name, fn in pieces.items():
        print(f"  piece {name:38s} {1e3 * median_s(fn, r):7.3f} ms")

    predictions = truth.uv_px.copy()
    predictions[~truth.visible] = np.nan
    rng = np.random.default_rng(0)
    predictions = predictions + rng.normal(0.0, 0.7, predictions.shape)

    def track_set():
        return detect_windows(images, predictions, levels, cfg)

    t_track = median_s(track_set, 5 * r, "track")
    print(f"tracking detect_windows        {1e3 * t_track:8.3f} ms / {len(images)}-camera set "
          f"of {predictions.shape[1]} LEDs (goal <= 0.3 ms); ratio track/full-frame set = "
          f"{t_track / (t_full * len(images)):.4f}")

    def object_set():
        return [detect_object_frame(f, cfg) for f in objects]

    t_obj = median_s(object_set, r, "object")
    print(f"object mode detect_object_frame {1e3 * t_obj:7.3f} ms / {len(images)}-camera set")
    ts = tile_set(objects)
    obj_levels = [object_frame_levels(f) for f in objects]
    t_search = median_s(lambda: search_object_frames(ts, range(len(objects)), obj_levels, cfg),
                        5 * r)
    print(f"object mode, compiled full search (tile_search) {1e3 * t_search:7.3f} ms / set"
          f" (ratio to detect_object_frame {t_search / t_obj:.3f})")
    print(f"minimum times (least loaded run): full-frame {1e3 * TIMES['full'] / len(images):.3f}"
          f" ms / frame, baseline {1e3 * TIMES['base'] / len(images):.3f} ms / frame, tracking"
          f" {1e3 * TIMES['track']:.3f} ms / set, object {1e3 * TIMES['object']:.3f} ms / set")
    tile_windows(rig, layout, args.repeats)
    sensor_step(rig, layout)
    rms, bound, recall, false_per_frame = accuracy(renderer, rig, points, normals, 8)
    print(f"accuracy (8 frame sets, default noise): isolated-blob centroid RMS {rms:.4f} px"
          f" (2-D) vs Cramer-Rao bound {bound:.4f} px (ratio {rms / bound:.2f}); recall"
          f" {recall:.4f}; false detections / frame {false_per_frame:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
