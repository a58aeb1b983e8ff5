"""Wand recordings for calibration: a 3-LED wand waved through the tracking
volume, and a 3-marker ground square that defines the world frame.

The wand is a straight bar with LEDs at `offsets_mm` along it (default
(0, 166, 500): 500 mm end to end, the middle LED at 166 mm so the ends can be
told apart). A person waves it: its centre wanders smoothly through the volume
(a sum of incommensurate sinusoids per axis, like a Lissajous path that fills a
box, at a hand's speed for the frame rate) and it turns continuously (azimuth
sweeps all directions, elevation nods within +-`max_elevation_deg` of the
horizontal, so the bar never points straight at the cameras below, where its
LEDs would merge).

Arrays: wand frames are (n_frames, n_leds, 3) world mm, LEDs in `offsets_mm`
order. Everything is a pure function of its arguments and the generator.
"""

from __future__ import annotations

import numpy as np

from irtrack.records.errors import ConfigError

WAND_OFFSETS_MM = (0.0, 166.0, 500.0)
# The default rig looks at (0, 0, -15) from ~2 m below; this box fills most of
# the views of its five cameras (the wing spans ~1500 x 400 mm there).
VOLUME_CENTER_MM = (0.0, 0.0, -15.0)
VOLUME_HALF_EXTENT_MM = (700.0, 700.0, 300.0)
# Ground square (an L-frame of three LEDs, like OptiTrack's CS-200): origin,
# a marker on +x, a marker on +y; the world frame is origin, x, z = x cross y.
GROUND_ARM_X_MM = 400.0
GROUND_ARM_Y_MM = 300.0


def _smooth_unit_path(t_s: np.ndarray, rng: np.random.Generator, low_hz: float,
                      high_hz: float, n_terms: int = 3) -> np.ndarray:
    """(n,) times [s] -> (n,) smooth path in [-1, 1] (sum of random sinusoids)."""
    freqs = rng.uniform(low_hz, high_hz, n_terms)
    phases = rng.uniform(0.0, 2 * np.pi, n_terms)
    amps = rng.uniform(0.5, 1.0, n_terms)
    path = (amps[:, None] * np.sin(2 * np.pi * freqs[:, None] * t_s + phases[:, None])).sum(0)
    return path / amps.sum()


def wand_frames(
    n_frames: int,
    rng: np.random.Generator,
    offsets_mm=WAND_OFFSETS_MM,
    center_mm=VOLUME_CENTER_MM,
    half_extent_mm=VOLUME_HALF_EXTENT_MM,
    max_elevation_deg: float = 50.0,
    frame_rate_hz: float = 250.0,
    wave_hz: tuple[float, float] = (0.12, 0.45),
    turns_per_s: float = 0.4,
) -> np.ndarray:
    """World positions of the wand LEDs in each frame: (n_frames, n_leds, 3) [mm].

    Frames are `1 / frame_rate_hz` apart in time, and the motion is a person's:
    the centre wanders at up to ~1.5 m/s (sinusoids of `wave_hz` per axis across
    the box), the bar turns `turns_per_s` times a second and nods in elevation.
    At 250 Hz an LED moves ~6 mm between frames and < 1 mm during a 0.5 ms
    exposure; 2000 frames (8 s) sweep the whole box.

    Args:
        n_frames: frames to generate (>= 1).
        rng: numpy Generator; the same seed gives the same frames, bit for bit.
        offsets_mm: (n_leds,) LED positions along the bar [mm], increasing.
        center_mm: (3,) centre of the waved volume, world [mm].
        half_extent_mm: (3,) half size of the box the wand centre fills [mm].
        max_elevation_deg: bar tilt out of the horizontal plane, at most [deg].
        frame_rate_hz: camera frame rate [Hz] (sets the time between frames).
        wave_hz: (low, high) frequency range of the centre's wandering [Hz].
        turns_per_s: azimuth turns of the bar per second.
    """
    if int(n_frames) != n_frames or n_frames < 1:
        raise ConfigError(f"n_frames must be an integer >= 1, found {n_frames!r}")
    if not frame_rate_hz > 0:
        raise ConfigError(f"frame_rate_hz must be > 0, found {frame_rate_hz!r}")
    offsets = np.asarray(offsets_mm, dtype=np.float64).reshape(-1)
    if offsets.size < 2 or not np.all(np.diff(offsets) > 0):
        raise ConfigError(
            f"wand offsets_mm must be >= 2 increasing values, found {offsets.tolist()}"
        )
    center = np.asarray(center_mm, dtype=np.float64).reshape(3)
    half = np.asarray(half_extent_mm, dtype=np.float64).reshape(3)
    t = np.arange(int(n_frames)) / float(frame_rate_hz)
    middle = center + half * np.stack([_smooth_unit_path(t, rng, *wave_hz) for _ in range(3)],
                                      axis=-1)
    azimuth = (2 * np.pi * turns_per_s * t + rng.uniform(0, 2 * np.pi)
               + 0.8 * _smooth_unit_path(t, rng, *wave_hz))
    elevation = np.deg2rad(max_elevation_deg) * _smooth_unit_path(t, rng, 0.2, 0.6)
    direction = np.stack([np.cos(elevation) * np.cos(azimuth),
                          np.cos(elevation) * np.sin(azimuth),
                          np.sin(elevation)], axis=-1)
    along = offsets - 0.5 * (offsets[0] + offsets[-1])  # held at its middle
    return middle[:, None, :] + along[None, :, None] * direction[:, None, :]


def ground_square_markers(
    origin_mm=(0.0, 0.0, 0.0),
    R_world_from_square: np.ndarray | None = None,
    arm_x_mm: float = GROUND_ARM_X_MM,
    arm_y_mm: float = GROUND_ARM_Y_MM,
) -> np.ndarray:
    """(3, 3) world positions [mm] of the ground square: origin, +x marker, +y marker.

    With the defaults the square's frame is the world frame itself, so a rig
    calibrated against it lands in the same frame as the truth.
    """
    R = np.eye(3) if R_world_from_square is None else np.asarray(R_world_from_square, float)
    local = np.array([[0.0, 0.0, 0.0], [arm_x_mm, 0.0, 0.0], [0.0, arm_y_mm, 0.0]])
    return local @ R.T + np.asarray(origin_mm, dtype=np.float64).reshape(3)
