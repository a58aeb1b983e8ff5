"""Test rigs and recordings for the calibration tests (built here, not in synthetic_data).

`small_rig`: four 752 x 480 cameras with real distortion in the corners of a
4 x 3 m room, 2.4 m up, looking at the middle of the room, a rig unlike the
default (different size, focal length, distortion, layout). `single_led`:
a single LED wandering through their common view, one sighting per camera and
frame, with a fraction of the sightings replaced by random pixels (outliers).
`ring_rig` (the issue's 7-camera ring and its variants: other sizes, lenses,
distances) with `wand_recording`; `target_rig` with a `two_plane_target` and its
`static_target_sightings`.
"""

from __future__ import annotations

import numpy as np

from calibration.sightings import Sightings
from irtrack.records.camera import Camera, look_at_rotation
from irtrack.records.rig import Rig

SIZE = (752, 480)
FOCAL_PX = 820.0
DIST = (-0.12, 0.01, 0.0, 0.0, 0.0)
TARGET = np.array([0.0, 0.0, 1000.0])


def small_rig() -> Rig:
    cams = []
    for i, (x, y) in enumerate([(2000, 1500), (-2000, 1500), (-2000, -1500), (2000, -1400)]):
        center = np.array([x, y, 2400.0 + 60.0 * i])
        R = look_at_rotation(center, TARGET, up_world=(0.0, 0.0, 1.0))
        f = FOCAL_PX * (1.0 + 0.02 * (i - 1.5))
        K = np.array([[f, 0.0, 375.5 + 2 * i], [0.0, f, 239.5 - i], [0.0, 0.0, 1.0]])
        cams.append(Camera.from_pose(f"c{i + 1}", SIZE, K, R, center, dist=np.array(DIST)))
    return Rig(tuple(cams))


def single_led(rig: Rig, n_frames: int, noise_px: float, outlier_fraction: float,
               seed: int) -> tuple[Sightings, np.ndarray]:
    """Sightings (n_cams, n_frames, 1, 2) and the (n_cams, n_frames) outlier mask."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_frames)
    path = np.stack([np.sin(2 * np.pi * (3.1 * t + 0.2)) * 1100 + np.sin(2 * np.pi * 17 * t) * 300,
                     np.sin(2 * np.pi * (4.3 * t + 0.7)) * 800 + np.cos(2 * np.pi * 13 * t) * 250,
                     1000 + np.sin(2 * np.pi * (2.2 * t)) * 600], axis=-1)
    uv = rig.project(path[:, None, :])  # (C, F, 1, 2)
    uv = uv + rng.normal(0.0, noise_px / np.sqrt(2), uv.shape)
    inside = np.stack([c.in_image(uv[i], 2.0) for i, c in enumerate(rig)])
    uv[~inside] = np.nan
    corrupt = inside[..., 0] & (rng.random(inside.shape[:2]) < outlier_fraction)
    n = int(corrupt.sum())
    uv[corrupt, 0] = rng.uniform([0, 0], [SIZE[0] - 1, SIZE[1] - 1], (n, 2))
    return Sightings(tuple(rig.names), uv, np.arange(n_frames)), corrupt


def ring_rig(n: int = 7, size=(1280, 1024), focal_px: float = 1100.0,
             dist=(-0.12, 0.02, 0.0, 0.0, 0.0), distance_mm: float = 1900.0,
             offset_px: float = 5.0) -> Rig:
    """n cameras on a ring 40 deg below the wand volume's centre (0, 0, -15), looking at
    it: focal lengths within 2 % of focal_px, principal points offset_px..offset_px + 2
    px off centre in different directions (the issue's 7-camera ring by default)."""
    target = np.array([0.0, 0.0, -15.0])
    cams = []
    for i in range(n):
        az = 2 * np.pi * i / n + 0.3
        el = np.deg2rad(40.0 + 8 * np.sin(1.3 * i))
        d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])
        c = target + distance_mm * (1 + 0.05 * np.cos(2.1 * i)) * d
        R = look_at_rotation(c, target, up_world=(0, 0, 1))
        f = focal_px * (1 + 0.02 * np.sin(0.7 * i + 1))
        ang, off = 2.4 * i + 0.5, offset_px + 2 * ((i * 0.37) % 1)
        K = np.array([[f, 0, (size[0] - 1) / 2 + off * np.cos(ang)],
                      [0, f, (size[1] - 1) / 2 + off * np.sin(ang)], [0, 0, 1]])
        cams.append(Camera.from_pose(f"cam{i}", size, K, R, c, dist=np.array(dist, float)))
    return Rig(tuple(cams))


def wand_recording(rig: Rig, n_frames: int, noise_px: float, seed: int,
                   offsets_mm=(0.0, 100.0, 250.0), frame_rate_hz: float = 25.0,
                   true_offsets_mm=None) -> Sightings:
    """Wand sightings of `rig`: the LEDs' projections plus Gaussian centroid noise
    (noise_px = RMS of the 2-D error), NaN outside the image. The wand is waved at a
    hand's speed for frame_rate_hz, so that n_frames sweep the volume; its LEDs sit at
    true_offsets_mm (default offsets_mm), the sightings claim offsets_mm."""
    from synthetic_data.wand import wand_frames

    rng = np.random.default_rng(seed)
    true = offsets_mm if true_offsets_mm is None else true_offsets_mm
    wand = wand_frames(n_frames, rng, offsets_mm=true, frame_rate_hz=frame_rate_hz)
    uv = rig.project(wand)
    uv = uv + rng.normal(0.0, noise_px / np.sqrt(2.0), uv.shape)
    inside = np.stack([c.in_image(uv[i], 1.0) for i, c in enumerate(rig)])
    uv[~inside] = np.nan
    return Sightings(tuple(rig.names), uv, np.arange(n_frames), offsets_mm)


def two_plane_target(n=(10, 8), spacing_mm: float = 60.0):
    """(ids, points (n, 3) mm) of a two-plane calibration target: two grids of
    n[0] x n[1] points on the planes x = 0 and y = 0 (ids from 100)."""
    a, b = np.meshgrid(np.arange(n[0]) * spacing_mm + 40.0, np.arange(n[1]) * spacing_mm)
    left = np.c_[np.zeros(a.size), a.ravel(), b.ravel()]
    right = np.c_[a.ravel(), np.zeros(a.size), b.ravel()]
    points = np.r_[left, right]
    return np.arange(len(points)) + 100, points


def target_rig(size=(1920, 1080)) -> Rig:
    """Three 1920 x 1080 cameras around the two-plane target, 1.1-1.3 m away, with
    principal points 8-14 px off centre, k1 -0.11, k2 0.06 and small p1, p2."""
    target = np.array([250.0, 250.0, 210.0])
    cams = []
    for i, az in enumerate((15.0, 45.0, 75.0)):
        a = np.deg2rad(az)
        c = target + (1100.0 + 80 * i) * np.array([np.cos(a), np.sin(a), 0.35])
        R = look_at_rotation(c, target, up_world=(0, 0, 1))
        f = 1500.0 + 60 * i
        K = np.array([[f, 0, (size[0] - 1) / 2 + 12 - 9 * i],
                      [0, f, (size[1] - 1) / 2 - 7 + 6 * i], [0, 0, 1]])
        cams.append(Camera.from_pose(f"cam{i}", size, K, R, c,
                                     dist=np.array([-0.11, 0.06, 4e-4, -3e-4, 0.0])))
    return Rig(tuple(cams))


def static_target_sightings(rig: Rig, points_mm: np.ndarray, frames: int, noise_px: float,
                            seed: int) -> Sightings:
    """(n_cams, frames, n_points, 2) sightings of a static target plus centroid noise."""
    rng = np.random.default_rng(seed)
    uv = rig.project(points_mm)
    uv = np.repeat(uv[:, None], frames, axis=1)
    uv = uv + rng.normal(0.0, noise_px / np.sqrt(2.0), uv.shape)
    inside = np.stack([c.in_image(uv[i], 2.0) for i, c in enumerate(rig)])
    uv[~inside] = np.nan
    return Sightings(tuple(rig.names), uv, np.arange(frames))
