"""`irtrack-calibrate --demo`: a synthetic wand recording with the default rig,
calibrated from a perturbed initial guess and compared with the truth.

Sightings are the true projections of the wand LEDs plus Gaussian centroid
noise of the detector's measured level (default 0.03 px RMS of the 2-D error,
i.e. 0.03/sqrt(2) px per axis), kept where they fall inside the image. This is
the honest fast route: rendering and detecting 10,000 full 2048 x 2048 frames
would not fit the 30 s budget, and what calibration consumes is centroids.
The only module of the package that imports synthetic_data (lazily, here).

Initial guess: focal length 10 % off (+10 % and -10 % on alternate cameras),
principal point at the image centre, no distortion, each camera rotated by 2 deg
about a random axis and moved 50 mm. The comparison with the truth is after a
similarity alignment of the camera centres (Umeyama), as the issue asks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.sightings import Sightings
from irtrack.records.camera import Camera, rotation_from_rodrigues
from irtrack.records.rig import Rig

# The synthetic wand is exact (its LEDs sit on the bar at the given offsets to machine
# precision); the demo tells the calibration so (a real wand: --wand-sigma-mm 0.02).
WAND_SIGMA_MM = 0.002
FOCAL_ERROR = 0.10
ROTATION_ERROR_DEG = 2.0
CENTER_ERROR_MM = 50.0
GROUND_FRAMES = 20


@dataclass(frozen=True, eq=False)
class DemoRecording:
    truth: Rig
    sightings: Sightings
    ground: Sightings  # 3 labelled ground-square markers (origin, +x, +y)
    initial_cameras: list[Camera]
    noise_px: float


def _noisy_projections(rig: Rig, points: np.ndarray, noise_px: float,
                       rng: np.random.Generator) -> np.ndarray:
    uv = rig.project(points)
    uv = uv + rng.normal(0.0, noise_px / np.sqrt(2.0), uv.shape)
    inside = np.stack([cam.in_image(uv[c], margin_px=1.0) for c, cam in enumerate(rig)])
    uv[~inside] = np.nan
    return uv


def make_demo(n_cameras: int = 5, n_frames: int = 2000, noise_px: float = 0.03,
              seed: int = 0, offsets_mm=(0.0, 166.0, 500.0)) -> DemoRecording:
    """Synthesise a wand recording, the ground square and a perturbed initial rig."""
    from synthetic_data.smartx_rig import default_rig
    from synthetic_data.wand import ground_square_markers, wand_frames

    rng = np.random.default_rng(seed)
    truth = default_rig(n_cameras)
    wand = wand_frames(n_frames, rng, offsets_mm=offsets_mm)
    uv = _noisy_projections(truth, wand, noise_px, rng)
    sightings = Sightings(tuple(truth.names), uv, np.arange(n_frames), offsets_mm)
    square = np.broadcast_to(ground_square_markers(), (GROUND_FRAMES, 3, 3))
    ground = Sightings(tuple(truth.names), _noisy_projections(truth, square, noise_px, rng),
                       np.arange(GROUND_FRAMES))
    initial = []
    for i, cam in enumerate(truth):
        w, h = cam.size_px
        f = cam.focal_px * (1.0 + FOCAL_ERROR * (1 if i % 2 == 0 else -1))
        K = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
        axis = rng.normal(size=3)
        dR = rotation_from_rodrigues(axis / np.linalg.norm(axis)
                                     * np.deg2rad(ROTATION_ERROR_DEG))
        step = rng.normal(size=3)
        center = cam.center_world_mm + CENTER_ERROR_MM * step / np.linalg.norm(step)
        initial.append(Camera.from_pose(cam.name, cam.size_px, K, dR @ cam.R_camera_from_world,
                                        center))
    return DemoRecording(truth, sightings, ground, initial, noise_px)


def similarity(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama: scale s, rotation R, translation t minimising |s R a_i + t - b_i|^2; (n, 3)."""
    ca, cb = a.mean(0), b.mean(0)
    A, B = a - ca, b - cb
    U, S, Vt = np.linalg.svd(B.T @ A / len(a))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (A * A).sum() * len(a))
    return s, R, cb - s * R @ ca


def _angle_deg(R: np.ndarray) -> float:
    return float(np.rad2deg(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def compare_with_truth(cameras: list[Camera], truth: Rig) -> dict:
    """Errors of calibrated cameras against the truth, after similarity alignment of
    the centres, and directly (in the calibrated world frame)."""
    c_cal = np.stack([c.center_world_mm for c in cameras])
    c_true = np.stack([c.center_world_mm for c in truth])
    s, R, t = similarity(c_cal, c_true)
    aligned = s * c_cal @ R.T + t
    center_err = np.linalg.norm(aligned - c_true, axis=1)
    rot_err = [_angle_deg(ct.R_camera_from_world @ (cc.R_camera_from_world @ R.T).T)
               for cc, ct in zip(cameras, truth, strict=True)]
    focal_err = [100.0 * abs(cc.matrix[0, 0] - ct.matrix[0, 0]) / ct.matrix[0, 0]
                 for cc, ct in zip(cameras, truth, strict=True)]
    direct = np.linalg.norm(c_cal - c_true, axis=1)
    direct_rot = [_angle_deg(ct.R_camera_from_world @ cc.R_camera_from_world.T)
                  for cc, ct in zip(cameras, truth, strict=True)]
    return {
        "camera_center_error_mm_max": float(center_err.max()),
        "camera_center_error_mm": center_err.tolist(),
        "rotation_error_deg_max": float(max(rot_err)),
        "rotation_error_deg": rot_err,
        "focal_error_pct_max": float(max(focal_err)),
        "focal_error_pct": focal_err,
        "alignment_scale": s,
        "world_center_error_mm_max": float(direct.max()),
        "world_rotation_error_deg_max": float(max(direct_rot)),
    }
