"""Coverage of the calibration's reported uncertainty on rendered rigs unlike the default.

For each of N rigs (seeded: camera count 3-6, image size, focal length, distortion,
distance and height of the ring, principal-point offsets, wand length and LED layout,
wand frame count and waving speed) the wand is rendered as PNG frames
(synthetic_data.dataset, the default sensor model), `irtrack-calibrate --frames`
calibrates it as a user would (--focal-px auto, no model flags), and every camera
centre coordinate and rotation increment is compared with the truth in the
calibration's own datum: the true rig mapped into the calibrated frame by the rigid
least-squares alignment of the centres (the wand fixes the scale), the rotation error
the increment w of R_ours = exp([w]x) R_true (camera axes, as the covariance's
parameters). z = error / reported std; the 95 % interval contains the truth when
|z| < 1.96.

    nice -n 10 .venv/bin/python benchmarks/calibration_coverage.py --rigs 20 \
        --json coverage.json

Prints one row per rig and the coverage with its 95 % Wilson interval; --json writes
every z value. Timings are reported, not used.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from calibration.cli import main as calibrate_main
from calibration.demo import similarity
from irtrack.records.camera import (
    Camera,
    look_at_rotation,
    rodrigues_from_rotation,
    rotation_from_rodrigues,
)
from irtrack.records.rig import Rig

Z95 = 1.959964


def random_rig(seed: int) -> tuple[Rig, dict]:
    """A ring of 3-6 cameras around the wand volume, every choice drawn from `seed`."""
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(3, 7))
    size = [(640, 512), (752, 480), (800, 600), (720, 540)][int(rng.integers(4))]
    fov_half_deg = rng.uniform(26.0, 36.0)  # half the horizontal field of view
    focal = (size[0] / 2) / np.tan(np.deg2rad(fov_half_deg))
    k1, k2 = rng.uniform(-0.2, -0.02), rng.uniform(0.0, 0.04)
    distance = rng.uniform(1700.0, 2300.0)
    elevation = rng.uniform(30.0, 55.0)
    target = np.array([0.0, 0.0, -15.0])
    cams = []
    az0 = rng.uniform(0, 2 * np.pi)
    for i in range(n):
        az = az0 + 2 * np.pi * i / n + rng.uniform(-0.25, 0.25)
        el = np.deg2rad(elevation + rng.uniform(-8, 8))
        d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])
        c = target + distance * rng.uniform(0.92, 1.08) * d
        aim = target + rng.uniform(-80, 80, 3)
        R = look_at_rotation(c, aim, up_world=(0, 0, 1))
        f = focal * rng.uniform(0.97, 1.03)
        ang, off = rng.uniform(0, 2 * np.pi), rng.uniform(1.0, 8.0)
        K = np.array([[f, 0, (size[0] - 1) / 2 + off * np.cos(ang)],
                      [0, f, (size[1] - 1) / 2 + off * np.sin(ang)], [0, 0, 1]])
        cams.append(Camera.from_pose(f"cam{i}", size, K, R, c,
                                     dist=np.array([k1, k2, 0.0, 0.0, 0.0])))
    length = rng.uniform(250.0, 500.0)
    middle = rng.uniform(0.25, 0.4) * length
    info = {"cameras": n, "size": list(size), "focal_px": float(focal), "k1": float(k1),
            "k2": float(k2), "distance_mm": float(distance), "elevation_deg": float(elevation),
            "wand_offsets_mm": [0.0, round(float(middle), 1), round(float(length), 1)],
            "wand_frames": int(rng.integers(100, 181)),
            "wand_fps": float(rng.uniform(18.0, 35.0))}
    return Rig(tuple(cams)), info


def _rotation_error(R_ours: np.ndarray, R_true: np.ndarray) -> np.ndarray:
    """(3,) w with R_ours = exp([w]x) R_true [rad]."""
    return np.asarray(rodrigues_from_rotation(R_ours @ R_true.T), float).reshape(3)


def z_scores(truth: Rig, cameras: list[Camera], summary: dict) -> dict:
    """Centre and rotation errors over their reported stds in the calibration's datum."""
    ours = np.stack([c.center_world_mm for c in cameras])
    true = np.stack([c.center_world_mm for c in truth])
    _, R, _ = similarity(true, ours)  # the rotation taking the truth into our frame
    aligned = (true - true.mean(0)) @ R.T + ours.mean(0)
    zc, zr = [], []
    for c, cam in enumerate(cameras):
        pc = summary["per_camera"][c]
        zc += list((ours[c] - aligned[c]) / np.array(pc["center_world_mm_std"]))
        # world -> camera of the truth, in our frame
        R_true_here = rotation_from_rodrigues(truth.cameras[c].rvec) @ R.T
        w = _rotation_error(rotation_from_rodrigues(cam.rvec), R_true_here)
        zr += list(np.rad2deg(w) / np.array(pc["rotation_deg_std"]))
    return {"centre": zc, "rotation": zr,
            "centre_rms_mm": float(np.sqrt(np.mean(np.sum((ours - aligned) ** 2, 1))))}


def run_rig(seed: int, workdir: Path, extra: list[str]) -> dict:
    from synthetic_data.dataset import DatasetConfig, write_dataset

    rig, info = random_rig(seed)
    data = workdir / f"rig{seed}"
    t0 = time.perf_counter()
    write_dataset(DatasetConfig(out_dir=data, n_frames=info["wand_frames"],
                                fps=info["wand_fps"], seed=seed, scenario="wand",
                                n_cameras=info["cameras"], resolution=tuple(info["size"]),
                                wand_offsets_mm=tuple(info["wand_offsets_mm"])),
                  progress=False, rig=rig)
    t1 = time.perf_counter()
    out, js = workdir / f"cal{seed}.toml", workdir / f"cal{seed}.json"
    offsets = ",".join(f"{v:g}" for v in info["wand_offsets_mm"])
    size = "x".join(str(v) for v in info["size"])
    code = calibrate_main(["--frames", str(data), "--wand", offsets, "--focal-px", "auto",
                           "--image-size", size, "--min-shared", "20", "-o", str(out),
                           "--json", str(js), "-q", "--no-progress", *extra])
    t2 = time.perf_counter()
    if code != 0:
        return {"seed": seed, **info, "failed": f"irtrack-calibrate exit {code}"}
    summary = json.loads(js.read_text())
    z = z_scores(rig, list(Rig.load(out)), summary)
    noise = [pc.get("noise_floor_px") for pc in summary["per_camera"]]
    excess = [pc.get("rms_over_noise_floor") for pc in summary["per_camera"]]
    models = [",".join(pc["model"]) for pc in summary["per_camera"]]
    return {"seed": seed, **info, **z, "noise_floor_px": noise, "rms_over_noise_floor": excess,
            "models": models,
            "render_s": t1 - t0, "calibrate_s": t2 - t1}


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson interval of a proportion k / n."""
    if n == 0:
        return float("nan"), float("nan")
    p, z2 = k / n, Z95 ** 2
    mid = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return mid - half, mid + half


def coverage(z: list[float]) -> dict:
    a = np.abs(np.asarray(z, float))
    k, n = int((a < Z95).sum()), len(a)
    lo, hi = wilson(k, n)
    return {"n": n, "inside": k, "coverage": k / n if n else float("nan"),
            "ci95": [lo, hi], "rms_z": float(np.sqrt(np.mean(a ** 2))) if n else float("nan")}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rigs", type=int, default=20, help="rigs to render and calibrate (default 20)")
    p.add_argument("--first-seed", type=int, default=0, help="seed of the first rig (default 0)")
    p.add_argument("--seeds", default=None, metavar="S,S,...",
                   help="rig seeds to run instead of --rigs from --first-seed")
    p.add_argument("--model", default=None,
                   help="force irtrack-calibrate's lens model, e.g. f,cx,cy,k1,k2 (default:"
                        " chosen per camera, as a user runs it)")
    p.add_argument("--json", type=Path, default=None, help="write every rig's z values here")
    args = p.parse_args(argv)
    if args.rigs < 1:
        p.error(f"--rigs {args.rigs}: give at least 1 rig")
    rows = []
    print(f"{'rig':>4} {'cams':>4} {'size':>8} {'f px':>6} {'frames':>6} {'centre mm':>9}"
          f" {'z rms c':>7} {'z rms r':>7} {'noise px':>8} {'rms/nf':>6} {'s':>5}")
    seeds = (range(args.first_seed, args.first_seed + args.rigs) if args.seeds is None
             else [int(v) for v in args.seeds.split(",")])
    extra = [] if args.model is None else ["--model", args.model]
    with tempfile.TemporaryDirectory(prefix="calcov-") as tmp:
        for seed in seeds:
            r = run_rig(seed, Path(tmp), extra)
            rows.append(r)
            if "failed" in r:
                print(f"{seed:>4} {r['cameras']:>4} failed: {r['failed']}")
                continue
            zc, zr = np.asarray(r["centre"]), np.asarray(r["rotation"])
            print(f"{seed:>4} {r['cameras']:>4} {r['size'][0]:>4}x{r['size'][1]:<3}"
                  f" {r['focal_px']:>6.0f} {r['wand_frames']:>6} {r['centre_rms_mm']:>9.3f}"
                  f" {np.sqrt(np.mean(zc ** 2)):>7.2f} {np.sqrt(np.mean(zr ** 2)):>7.2f}"
                  f" {np.median(r['noise_floor_px']):>8.4f}"
                  f" {np.median(r['rms_over_noise_floor']):>6.2f}"
                  f" {r['render_s'] + r['calibrate_s']:>5.1f}", flush=True)
    ok = [r for r in rows if "failed" not in r]
    result = {"rigs": len(rows), "failed": len(rows) - len(ok),
              "centre": coverage([z for r in ok for z in r["centre"]]),
              "rotation": coverage([z for r in ok for z in r["rotation"]]),
              "per_rig": rows}
    for name in ("centre", "rotation"):
        c = result[name]
        print(f"{name:<8} 95 % intervals contain the truth {100 * c['coverage']:.1f} %"
              f" [{100 * c['ci95'][0]:.1f}, {100 * c['ci95'][1]:.1f}] of {c['n']}"
              f" coordinates; RMS z {c['rms_z']:.2f} (goal 90-98 %)")
    if args.json:
        from irtrack.io.files import write_json

        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
