"""Calibration wall time and accuracy: 5 cameras x 2000 wand frames (the --demo
recording), ours against aniposelib's `CameraGroup.bundle_adjust_iter` on the same
sightings from the same perturbed initial guess, in the same process.

Both start from the demo's initial rig (focal 10 % off, principal point at the
image centre, no distortion, poses rotated 2 deg and moved 50 mm). Ours chooses the
model per camera (it frees f, cx, cy, k1, k2 on this rig) and computes the
covariance and the residual analysis as irtrack-calibrate does. aniposelib
fits rotation, translation, focal, k1 and k2 (extra_dist) but not the principal
point nor the wand; its scale is free, so centres are compared after a similarity
alignment (as ours are) and its wand is reported as the scale-free score
100 x std / mean; its "rms px" is the error figure bundle_adjust_iter returns.
The ratio line compares wall times (>1: aniposelib slower).
aniposelib is a test-only peer (scripts/install_peers.sh); it is skipped if absent.

    .venv/bin/python benchmarks/bench_calibrate.py [--repeats N] [--frames N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from calibration.calibrate import CalibrationOptions, calibrate
from calibration.demo import WAND_SIGMA_MM, compare_with_truth, make_demo
from calibration.model import RigState
from calibration.report import summarise
from calibration.sighting_points import triangulate_sightings
from irtrack.records.camera import Camera


def ours(demo):
    result = calibrate(demo.sightings, demo.initial_cameras,
                       CalibrationOptions(wand_sigma_mm=WAND_SIGMA_MM))  # models chosen per camera
    summary = summarise(result, demo.sightings)
    err = compare_with_truth(result.cameras, demo.truth)
    return {"rms_px": summary["reprojection_rms_px"],
            "wand_score": summary["wand_score"],
            "mean_3d_error_mm": summary["mean_3d_error_mm"], **err}


def anipose(demo):
    from aniposelib.cameras import Camera as ACamera
    from aniposelib.cameras import CameraGroup

    cams = [ACamera(matrix=c.matrix, dist=c.dist, size=c.size_px, rvec=c.rvec, tvec=c.tvec_mm,
                    name=c.name, extra_dist=True) for c in demo.initial_cameras]
    group = CameraGroup(cams)
    s = demo.sightings
    p2ds = s.uv_px.reshape(s.n_cams, -1, 2)
    error = group.bundle_adjust_iter(p2ds, verbose=False)
    cameras = [Camera(c.get_name(), tuple(c.get_size()), c.get_camera_matrix(),
                      np.asarray(c.get_distortions(), float).reshape(-1)[:5],
                      np.asarray(c.get_rotation(), float).reshape(3),
                      np.asarray(c.get_translation(), float).reshape(3)) for c in group.cameras]
    err = compare_with_truth(cameras, demo.truth)
    state = RigState.from_cameras(cameras, np.zeros((1, 1, 3)))
    ends = s.uv_px[:, :, [0, -1]].reshape(s.n_cams, -1, 2)
    points = triangulate_sightings(state, ends).reshape(s.n_frames, 2, 3)
    lengths = np.linalg.norm(points[:, 1] - points[:, 0], axis=-1)
    lengths = lengths[np.isfinite(lengths)]
    return {"rms_px": float(error), "wand_score": float(100 * lengths.std() / lengths.mean()),
            "mean_3d_error_mm": float("nan"), **err}


def timed(fn, demo, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(demo)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--frames", type=int, default=2000)
    args = p.parse_args()
    demo = make_demo(n_cameras=5, n_frames=args.frames, noise_px=0.03, seed=0)
    rows = [("irtrack calibrate", *timed(ours, demo, args.repeats))]
    try:
        import aniposelib  # noqa: F401

        rows.append(("aniposelib bundle_adjust_iter", *timed(anipose, demo, args.repeats)))
    except ImportError:
        print("aniposelib not installed (scripts/install_peers.sh): peer skipped")
    print(f"5 cameras x {args.frames} wand frames, 0.03 px noise, median of {args.repeats}")
    print(f"{'solver':<32}{'wall s':>8}{'rms px':>9}{'centre mm':>11}{'rot deg':>9}"
          f"{'focal %':>9}{'wand score':>11}{'3-D err mm':>11}")
    for name, t, r in rows:
        print(f"{name:<32}{t:>8.2f}{r['rms_px']:>9.4f}{r['camera_center_error_mm_max']:>11.4f}"
              f"{r['rotation_error_deg_max']:>9.4f}{r['focal_error_pct_max']:>9.4f}"
              f"{r['wand_score']:>11.4f}{r['mean_3d_error_mm']:>11.4f}")
    if len(rows) == 2:
        print(f"ratio aniposelib / irtrack wall time: {rows[1][1] / rows[0][1]:.2f}")


if __name__ == "__main__":
    main()
