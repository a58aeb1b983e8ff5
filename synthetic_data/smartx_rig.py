"""The SmartX-Alpha rig: five cameras like the OptiTrack Prime^x 41 under the wing.

`default_rig(n_cameras, resolution)` -> irtrack.records.rig.Rig of calibrated `Camera`s (the
truth the renderer draws with and that irtrack-synth writes as calibration.toml).

Prime^x 41: 4.1 MP (2048 x 2048 px), 51 deg horizontal field of view, 250 FPS.
Camera 0 looks up from almost straight below the wing; the others stand on a
ring 35 deg off the vertical, every camera about 2 m from the wing's centre, so
every LED of the baseline wing is seen by every camera (>= 3 required).
Any camera count >= 2 and any resolution work: the focal length keeps the field
of view, the ring spreads the extra cameras evenly.
"""

from __future__ import annotations

import numpy as np

from irtrack.records.camera import (
    Camera,
    look_at_rotation,
    rodrigues_from_rotation,
    rotation_from_rodrigues,
)
from irtrack.records.errors import ConfigError
from irtrack.records.rig import Rig

FIELD_OF_VIEW_DEG = 51.0
DISTANCE_MM = 2000.0
RING_TILT_DEG = 35.0
FRAME_RATE_HZ = 250.0
# Mild barrel distortion of a machine-vision lens (about 8 px at the image edge).
DISTORTION = (-0.035, 0.008, 0.0, 0.0, 0.0)
TARGET_WORLD_MM = (0.0, 0.0, -15.0)  # the wing's centre in the baseline pose
# irtrack-synth --bump: the turn's unit axis in the camera frame (tilted, off every image axis)
BUMP_AXIS = tuple(float(v) for v in np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2]))
MAX_BUMP_DEG = 10.0


def default_rig(n_cameras: int = 5, resolution: tuple[int, int] = (2048, 2048)) -> Rig:
    """n_cameras (>= 2) Prime^x 41-like cameras of `resolution` (width, height) px."""
    if int(n_cameras) != n_cameras or n_cameras < 2:
        raise ConfigError(f"a rig needs >= 2 cameras to triangulate, asked for {n_cameras}")
    width, height = (int(r) for r in resolution)
    if width < 16 or height < 16:
        raise ConfigError(f"resolution {width}x{height} is too small; use e.g. 2048x2048")
    f = 0.5 * width / np.tan(np.deg2rad(FIELD_OF_VIEW_DEG) / 2)
    target = np.asarray(TARGET_WORLD_MM)
    cameras = []
    for i in range(n_cameras):
        if i == 0:
            tilt, azimuth = np.deg2rad(8.0), np.deg2rad(200.0)
        else:
            tilt = np.deg2rad(RING_TILT_DEG)
            azimuth = np.deg2rad(45.0) + 2 * np.pi * (i - 1) / (n_cameras - 1)
        direction = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                              -np.cos(tilt)])
        center = target + DISTANCE_MM * direction
        R = look_at_rotation(center, target, up_world=(1.0, 0.0, 0.0))
        # principal points a few pixels off centre, different per camera
        cx = (width - 1) / 2 + 3.0 * np.cos(1.7 * i)
        cy = (height - 1) / 2 + 3.0 * np.sin(2.3 * i)
        K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
        cameras.append(Camera.from_pose(f"cam{i}", (width, height), K, R, center,
                                        dist=np.array(DISTORTION)))
    return Rig(tuple(cameras), {"model": "OptiTrack Prime^x 41-like",
                                "frame_rate_hz": FRAME_RATE_HZ})


def bumped_rig(rig: Rig, bumps: dict) -> Rig:
    """The rig with cameras turned about their optical centre: bumps = {camera: (unit axis in
    the camera frame (3,), angle deg)}; R' = R(axis, angle) R, the centre kept."""
    cams = []
    for cam in rig:
        if cam.name in bumps:
            axis, deg = bumps[cam.name]
            turn = rotation_from_rodrigues(np.radians(deg) * np.asarray(axis, float))
            R = turn @ cam.R_camera_from_world
            cam = cam.with_pose(rodrigues_from_rotation(R), -R @ cam.center_world_mm)
        cams.append(cam)
    return rig.replace_cameras(cams)


def bumped_camera(rig: Rig, name: str, deg: float) -> Rig:
    """The rig with camera `name` turned by `deg` about BUMP_AXIS (irtrack-synth --bump)."""
    if name not in rig.names:
        raise ConfigError(f"--bump: no camera {name!r} in the rig ({', '.join(rig.names)});"
                          f" e.g. --bump {rig.names[-1]}:0.5@250")
    return bumped_rig(rig, {name: (np.asarray(BUMP_AXIS), float(deg))})


def check_bump(bump: tuple[str, float, int], n_frames: int) -> None:
    """ConfigError unless bump = (camera, deg, frame) turns by 0 < |deg| <= MAX_BUMP_DEG at
    a frame inside a sequence of n_frames (not the first: the rig before must be seen)."""
    _, deg, at = bump
    if not (np.isfinite(deg) and 0 < abs(deg) <= MAX_BUMP_DEG):
        raise ConfigError(f"--bump: {deg:g} deg; turn a camera by 0 < |DEG| <= {MAX_BUMP_DEG:g},"
                          " e.g. --bump cam2:0.5@250")
    if int(at) != at or not 0 < at < n_frames:
        raise ConfigError(f"--bump: frame {at} is not inside the sequence (1 to {n_frames - 1});"
                          " e.g. --bump cam2:0.5@250")
