"""How a recording looks in the viewer: colours, sizes, the display image, the framing.

Pure helpers of irtrack.io.recording (no recording stream here):
- colours of the time series by role (reference grey, measured blue, truth a thin orange) and
  by channel, and a palette of 12 distinct colours for anything else;
- ``display_image``: a camera frame reduced for display (DISPLAY_POOL x DISPLAY_POOL max-pool,
  the background set to black, then a 5 x 5 dilation), so that an LED blob of 3-4 px stays a
  visible spot when a 2048 px frame is shown a few hundred screen pixels wide (and the image of
  a dark frame compresses to little); the tracker never sees it;
- ``REPROJECTION_HALF_PX``: reprojections are drawn as squares of that half size around the
  markers, which leave the blob and the detection inside them visible;
- ``eye_from_points`` / ``bounds_from_points``: where the 3-D view's eye looks from (above and
  in front of the trailing edge, at 1.3 spans, looking at a point a quarter of the way from the
  wing to the cameras below it, so that the wing spans most of the view's width and the cameras
  stay in its lower part) and the part of each camera's image that holds the wing.
Units: mm in the world (z up), px in images (u right, v down).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from irtrack.records.frames import ObjectFrame

DISPLAY_POOL = 4  # a display pixel covers DISPLAY_POOL x DISPLAY_POOL sensor pixels
DISPLAY_FLOOR_DN = 12.0  # grey levels up to this above the background are shown black
REPROJECTION_HALF_PX = 30.0  # sensor px (a blob is 3-4 px, ~20 on display)


@dataclass(frozen=True)
class SeriesStyle:
    """One time series in a plot: legend name, RGB colour, line width (ui points)."""

    name: str
    color: tuple[int, ...]  # RGB or RGBA
    width: float = 1.5


ROLE_COLORS = {  # the same role has the same colour in every plot of z
    "reference": (150, 150, 150),
    "measured": (31, 119, 180),
    "true": (255, 127, 14, 190),  # thin and a little transparent: the measurement shows through
}
ROLE_WIDTHS = {"reference": 2.5, "measured": 2.0, "true": 0.8}
CHANNEL_COLORS = ((0, 150, 136), (156, 39, 176))  # the two controlled channels (3, 4)
LIMIT_COLORS = ((214, 39, 40), (140, 20, 20))  # the upper and the lower servo limit
PALETTE = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
    (0, 0, 128), (255, 215, 0),
)


def role_style(channel: str, role: str) -> SeriesStyle:
    """z3 reference / measured / true: '<channel> <role>' in its role's colour and width."""
    return SeriesStyle(f"{channel} {role}", ROLE_COLORS[role], ROLE_WIDTHS[role])


def display_image(frame) -> np.ndarray:
    """(ceil(h / P), ceil(w / P)) uint8 display image of a camera frame, P = DISPLAY_POOL: the
    maximum of each P x P block, less the background (an ObjectFrame's background_dn, else the
    median) and DISPLAY_FLOOR_DN, stretched so that the brightest pixel is white, dilated by two
    display pixels. frame: (h, w) uint8 / uint16 array or an ObjectFrame (pooled tile by tile
    when its tiles align with the blocks, without building the full frame)."""
    p = DISPLAY_POOL
    background = float(frame.background_dn) if isinstance(frame, ObjectFrame) else None
    if isinstance(frame, ObjectFrame) and frame.tile_px % p == 0 and frame.tiles.size:
        w, h = frame.size_px
        t = frame.tile_px // p
        out = np.full((-(-h // p), -(-w // p)), round(frame.background_dn),
                      dtype=frame.tiles.dtype)
        pooled = frame.tiles.reshape(-1, t, p, t, p).max(axis=(2, 4))
        v0, u0 = frame.origins_px[:, 1] // p, frame.origins_px[:, 0] // p
        rows = (v0[:, None] + np.arange(t))[:, :, None]
        cols = (u0[:, None] + np.arange(t))[:, None, :]
        ok = (rows < out.shape[0]) & (cols < out.shape[1])
        rr, cc = np.broadcast_arrays(rows, cols)
        out[rr[ok], cc[ok]] = pooled[ok]
    else:
        img = frame.to_image() if isinstance(frame, ObjectFrame) else np.asarray(frame)
        h, w = img.shape
        padded = np.zeros((-(-h // p) * p, -(-w // p) * p), dtype=img.dtype)
        padded[:h, :w] = img
        out = padded.reshape(padded.shape[0] // p, p, padded.shape[1] // p, p).max(axis=(1, 3))
    if background is None:
        background = float(np.median(out[::8, ::8]))
    level = out.astype(np.float32) - (background + DISPLAY_FLOOR_DN)
    peak = float(level.max())
    out = (np.clip(level * (255.0 / peak), 0, 255) if peak > 0 else np.zeros_like(level))
    return cv2.dilate(out.astype(np.uint8), np.ones((5, 5), np.uint8))


def eye_from_points(points_world_mm: np.ndarray, box_world_mm: np.ndarray | None = None,
                    cameras_world_mm: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(eye position (3,), look target (3,)) in mm for the markers (n, 3) of one frame.

    The span axis runs from the first to the second wing-box marker (root to tip) when they
    are given (box_world_mm (3, 3)), else along the longer horizontal side of the markers'
    bounding box; the chord axis points from the wing box to the other markers (the trailing
    edge). The target is the centre of the bounding box, moved a quarter of the way towards the
    mean of the camera centres (cameras_world_mm (k, 3)) when they are given; the eye is 1.3
    spans away, above the wing and towards its trailing edge (z up).
    """
    pts = np.asarray(points_world_mm, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    target = (lo + hi) / 2.0
    span_mm = float(np.max(hi - lo))
    up = np.array([0.0, 0.0, 1.0])
    box = None if box_world_mm is None else np.asarray(box_world_mm, float).reshape(-1, 3)
    s = np.eye(3)[int(np.argmax((hi - lo)[:2]))]  # the longer horizontal side
    box_centre = target
    if box is not None and len(box) >= 2 and np.all(np.isfinite(box[:2])):
        root_to_tip = box[1] - box[0] - up * ((box[1] - box[0]) @ up)
        if np.linalg.norm(root_to_tip) > 1e-9:
            s, box_centre = root_to_tip, box.mean(axis=0)
    s = s / np.linalg.norm(s)
    c = pts.mean(axis=0) - box_centre
    c = c - up * (c @ up) - s * (c @ s)
    c = c / np.linalg.norm(c) if np.linalg.norm(c) > 1e-9 else np.cross(up, s)
    if cameras_world_mm is not None and len(cameras_world_mm):
        target = target + 0.25 * (np.asarray(cameras_world_mm, float).mean(axis=0) - target)
    direction = 0.2 * c + 0.4 * up
    eye = target + 1.3 * span_mm * direction / np.linalg.norm(direction)
    return eye, target


def bounds_from_points(uv_px: np.ndarray, size_px: tuple[int, int], margin: float = 0.12
                       ) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """((u0, u1), (v0, v1)) px: the bounding box of the finite points uv_px (n, 2) grown by
    `margin` of its size on each side (at least 60 px), inside the image; None if no point
    falls in the image."""
    uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
    w, h = size_px
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    uv = uv[(uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)]
    if len(uv) == 0:
        return None
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    pad = np.maximum(margin * (hi - lo), 60.0)
    lo, hi = np.maximum(lo - pad, 0.0), np.minimum(hi + pad, [w, h])
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))
