"""Test rigs and recordings for the calibration tests (built here, not in synthetic_data).

`small_rig`: four 752 x 480 cameras with real distortion in the corners of a
4 x 3 m room, 2.4 m up, looking at the middle of the room, a rig unlike the
default (different size, focal length, distortion, layout). `single_led`:
a single LED wandering through their common view, one sighting per camera and
frame, with a fraction of the sightings replaced by random pixels (outliers).
"""

from __future__ import annotations

import numpy as np

from calibration.sightings import Sightings
from irtrack.camera import Camera, look_at_rotation
from irtrack.rig import Rig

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
