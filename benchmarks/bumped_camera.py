"""A camera bumped mid-sequence on rendered frames, re-estimated by irtrack-track --recalibrate.

Renders the default wing scenario at 250 Hz (irtrack-synth --bump CAM:DEG@FRAME: the camera
turned about its optical centre, about a tilted axis, from that frame on), tracks the
folder with `irtrack-track --recalibrate` starting from the calibration before the bump,
and reports: the time from the bump to the re-estimate [s] (goal <= 2 s), the re-estimated
pose against the true moved one (bumped.toml) [deg, mm], the 3-D RMS against the truth
over the 0.5 s before the bump and over the last 0.5 s (after the update; goal within
1.2x of before), and how many changes were made (goal: 1). With --deg 0 nothing is
bumped: an unmoved rig, which must see no change.

    nice -n 10 .venv/bin/python benchmarks/bumped_camera.py --json bump.json
    nice -n 10 .venv/bin/python benchmarks/bumped_camera.py --deg 0 --frames 1000

The resolution defaults to 1024 x 1024 (the default rig's field of view; rendering
2048 x 2048 PNGs costs ~4x the time). Timings are printed, never used.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from irtrack.cli.track import main as track_main
from irtrack.records.camera import rotation_from_rodrigues
from irtrack.records.rig import Rig
from synthetic_data.cli import main as synth_main

FPS = 250.0


def _positions(path: Path, marker_key: str = "marker") -> dict:
    with open(path, newline="") as f:
        return {(int(r["frame"]), r[marker_key]): np.array([float(r[k]) for k in
                                                           ("x_mm", "y_mm", "z_mm")])
                for r in csv.DictReader(f)}


def window_rms(tracked: dict, truth: dict, frames: range) -> float:
    """3-D RMS [mm] of the tracked markers against the truth over `frames` (finite only)."""
    chosen = set(frames)
    e = [np.linalg.norm(p - truth[k]) for k, p in tracked.items()
         if k[0] in chosen and k in truth and np.all(np.isfinite(p))]
    return float(np.sqrt(np.mean(np.square(e)))) if e else float("nan")


def pose_error(a, b) -> tuple[float, float]:
    """(rotation [deg], centre [mm]) between two cameras."""
    dR = rotation_from_rodrigues(a.rvec) @ rotation_from_rodrigues(b.rvec).T
    angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    return float(angle), float(np.linalg.norm(a.center_world_mm - b.center_world_mm))


def run(workdir: Path, camera: str, deg: float, bump_frame: int, frames: int,
        resolution: str, seed: int, data: Path | None = None) -> dict:
    """Render (unless `data` is given), track with --recalibrate, and score."""
    t0 = time.perf_counter()
    if data is None:
        data = workdir / "frames"
        argv = ["--out", str(data), "--frames", str(frames), "--resolution", resolution,
                "--seed", str(seed), "--quiet"]
        if deg:
            argv += ["--bump", f"{camera}:{deg:g}@{bump_frame}"]
        if synth_main(argv) != 0:
            raise SystemExit("irtrack-synth failed")
    t1 = time.perf_counter()
    markers, js, new = workdir / "markers.csv", workdir / "track.json", workdir / "new.toml"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = track_main(["--frames", str(data), "--calibration",
                           str(data / "calibration.toml"), "--scene", str(data / "scene.toml"),
                           "--out", str(markers), "--json", str(js), "--recalibrate", str(new),
                           "--quiet"])
    if code != 0:
        raise SystemExit(f"irtrack-track exit {code}")
    t2 = time.perf_counter()
    doc = json.loads(js.read_text())
    changes = doc["calibration_changes"] or []
    tracked, truth = _positions(markers), _positions(data / "truth_markers.csv")
    n = max(f for f, _ in tracked) + 1
    half = int(FPS / 2)
    before = range(max(0, bump_frame - half), bump_frame)
    out = {"camera": camera, "deg": deg, "bump_frame": bump_frame, "frames": n,
           "resolution": resolution, "seed": seed, "changes": changes,
           "warnings": [str(w.message) for w in caught],
           "rms_before_mm": window_rms(tracked, truth, before),
           "rms_last_half_s_mm": window_rms(tracked, truth, range(n - half, n)),
           "render_s": t1 - t0, "track_s": t2 - t1}
    out["ratio_after_before"] = out["rms_last_half_s_mm"] / out["rms_before_mm"]
    if changes:
        out["delay_s"] = changes[0]["time_s"] - bump_frame / FPS
    if (data / "bumped.toml").is_file():
        moved, estimate = Rig.load(data / "bumped.toml")[camera], Rig.load(new)[camera]
        out["estimate_error_deg"], out["estimate_error_mm"] = pose_error(estimate, moved)
        out["bump_left_deg"] = pose_error(Rig.load(data / "calibration.toml")[camera], moved)[0]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--camera", default="cam2", help="camera to bump (default cam2)")
    p.add_argument("--deg", type=float, default=0.5, help="turn [deg]; 0: no bump (default 0.5)")
    p.add_argument("--bump-frame", type=int, default=150, help="frame of the bump (default 150,"
                   " 0.6 s)")
    p.add_argument("--frames", type=int, default=700, help="frames at 250 Hz (default 700)")
    p.add_argument("--resolution", default="1024x1024", help="WxH (default 1024x1024)")
    p.add_argument("--seed", type=int, default=3, help="irtrack-synth seed (default 3)")
    p.add_argument("--data", type=Path, default=None,
                   help="an irtrack-synth folder already rendered with these settings")
    p.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bump-") as tmp:
        r = run(Path(tmp), args.camera, args.deg, args.bump_frame, args.frames,
                args.resolution, args.seed, args.data)
    what = (f"{args.camera} turned {args.deg:g} deg at frame {args.bump_frame}" if args.deg
            else "no camera moved")
    print(f"{r['frames']} frames at 250 Hz, {r['resolution']}, {what}: {len(r['changes'])}"
          " change(s)")
    for c in r["changes"]:
        print(f"  {c['camera']} at {c['time_s']:.3f} s: {c['rotation_deg']:.3f} deg,"
              f" {c['shift_mm']:.2f} mm, residual {c['rms_before_px']:.2f} ->"
              f" {c['rms_after_px']:.3f} px")
    if "delay_s" in r:
        print(f"re-estimated {r['delay_s']:.3f} s after the bump (goal <= 2 s)")
    if "estimate_error_deg" in r:
        print(f"estimate vs the true moved pose: {r['estimate_error_deg']:.4f} deg,"
              f" {r['estimate_error_mm']:.3f} mm (the bump: {r['bump_left_deg']:.3f} deg)")
    print(f"3-D RMS: {r['rms_before_mm']:.4f} mm over the 0.5 s before the bump,"
          f" {r['rms_last_half_s_mm']:.4f} mm over the last 0.5 s: x{r['ratio_after_before']:.2f}"
          f" (goal <= 1.2); render {r['render_s']:.0f} s, track {r['track_s']:.0f} s")
    if args.json:
        from irtrack.io.files import write_json

        write_json(args.json, r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
