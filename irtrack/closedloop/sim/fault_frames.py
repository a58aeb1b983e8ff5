"""Camera faults on rendered frames: a camera turned after its calibration, a camera that
delivers nothing, and stray reflections beside the LEDs' images.

A knocked camera's rig is synthetic_data.smartx_rig.bumped_rig; ``blank(frame)`` is the frame of a
dark camera (no tile above the object threshold, so nothing is sent);
``add_reflections(frame, uv_px, peak_dn, sigma_px)`` adds Gaussian spots to an ObjectFrame's
tiles (the light adds to what is there; new tiles start from the background);
``reflections_beside(rng, n, uv_px, peak_dn, sigma_px)`` draws n spots of one camera beside
random LEDs of that camera's image: 6-40 px from the LED's blob in a random direction, 0.3-1 x
its peak, 1.4 x its width (a reflection of the LED in the wing's skin or the stand).

Pixels (u, v) = (column, row); ObjectFrame tiles are (tile_px, tile_px) on the fixed grid.
"""

from __future__ import annotations

import numpy as np

from irtrack.records.frames import ObjectFrame

REFLECTION_DISTANCE_PX = (6.0, 40.0)
REFLECTION_PEAK = (0.3, 1.0)  # of the LED's peak
REFLECTION_SIGMA_SCALE = 1.4


def blank(frame):
    """The frame of a camera that sees nothing: an ObjectFrame without tiles, or a whole frame
    of zeros."""
    if isinstance(frame, ObjectFrame):
        return ObjectFrame(frame.camera, frame.size_px, frame.tile_px, np.zeros((0, 2), np.int32),
                           np.zeros((0, frame.tile_px, frame.tile_px), frame.tiles.dtype),
                           frame.background_dn)
    return np.zeros_like(frame)


def reflections_beside(rng: np.random.Generator, n: int, uv_px: np.ndarray, peak_dn: np.ndarray,
                       sigma_px: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n spots (uv (n, 2) px, peak (n,) DN, sigma (n,) px) beside random LEDs among those with a
    finite image position uv_px (k, 2) [px], peak_dn (k,), sigma_px (k,)."""
    seen = np.flatnonzero(np.isfinite(uv_px[:, 0]) & (peak_dn > 0))
    if not len(seen) or n <= 0:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    led = rng.choice(seen, n)
    angle = rng.uniform(0.0, 2.0 * np.pi, n)
    dist = rng.uniform(*REFLECTION_DISTANCE_PX, n)
    uv = uv_px[led] + dist[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    peak = rng.uniform(*REFLECTION_PEAK, n) * peak_dn[led]
    return uv, peak, REFLECTION_SIGMA_SCALE * sigma_px[led]


def add_reflections(frame: ObjectFrame, uv_px: np.ndarray, peak_dn: np.ndarray,
                    sigma_px: np.ndarray) -> ObjectFrame:
    """The frame with Gaussian spots peak * exp(-d^2 / (2 sigma^2)) added (within 3 sigma),
    uv_px (n, 2) [px], peak_dn (n,), sigma_px (n,) [px]; spots off the sensor are dropped."""
    t = frame.tile_px
    w, h = frame.size_px
    vmax = np.iinfo(frame.tiles.dtype).max
    tiles = {tuple(o): tile.astype(np.float64) for o, tile in
             zip(frame.origins_px.tolist(), frame.tiles, strict=True)}
    background = float(round(frame.background_dn))
    for (u, v), peak, sigma in zip(uv_px, peak_dn, sigma_px, strict=True):
        if not (0 <= u < w and 0 <= v < h):
            continue
        r = int(np.ceil(3.0 * sigma))
        u0, u1 = max(int(u) - r, 0), min(int(u) + r + 1, w)
        v0, v1 = max(int(v) - r, 0), min(int(v) + r + 1, h)
        cols, rows = np.arange(u0, u1), np.arange(v0, v1)
        spot = peak * np.exp(-((rows[:, None] - v) ** 2 + (cols[None, :] - u) ** 2)
                             / (2.0 * sigma * sigma))
        for tv in range(v0 // t * t, v1, t):
            for tu in range(u0 // t * t, u1, t):
                tile = tiles.get((tu, tv))
                if tile is None:
                    tile = tiles[(tu, tv)] = np.full((t, t), background)
                a0, a1 = max(v0, tv), min(v1, tv + t)
                b0, b1 = max(u0, tu), min(u1, tu + t)
                tile[a0 - tv : a1 - tv, b0 - tu : b1 - tu] += spot[a0 - v0 : a1 - v0,
                                                                  b0 - u0 : b1 - u0]
    origins = sorted(tiles, key=lambda o: (o[1], o[0]))
    stack = np.array([np.clip(np.round(tiles[o]), 0, vmax) for o in origins],
                     dtype=frame.tiles.dtype).reshape(-1, t, t)
    return ObjectFrame(frame.camera, frame.size_px, t, np.array(origins, np.int32).reshape(-1, 2),
                       stack, frame.background_dn)
