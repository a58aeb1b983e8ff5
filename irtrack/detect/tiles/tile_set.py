"""The object-mode frames of one frame set, laid out once for the compiled kernels.

Takes n_cams ObjectFrames (irtrack.records.frames: (n, t, t) uint8/uint16 tiles, their (u0, v0)
origins [px], the background of the unsent pixels [DN]) of one tile size and dtype; gives
a `TileSet`: every camera's tiles concatenated into one array, each tile's camera and
origin, and the (n_cams, grid_h, grid_w) lookup grid through which the kernels read a
pixel (irtrack.detect.tiles.tile_pixels.TileImages). The kernels fill the grid from the tiles on
entry and reset it to -1 on return, so one grid per rig shape serves every frame set.
Used by the tracking windows (irtrack.detect.tiles.tile_windows) and the full search
(irtrack.detect.tiles.tile_search) of the same set.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from irtrack.detect.tiles.tile_pixels import TileImages
from irtrack.records.errors import FrameError
from irtrack.records.frames import ObjectFrame

_LUTS: dict[tuple[int, int, int], np.ndarray] = {}


def _lut(n_cams: int, grid_h: int, grid_w: int) -> np.ndarray:
    """The reused (n_cams, grid_h, grid_w) int32 lookup grid, all -1 between calls."""
    key = (n_cams, grid_h, grid_w)
    lut = _LUTS.get(key)
    if lut is None:
        lut = _LUTS[key] = np.full(key, -1, np.int32)
    return lut


@dataclass(frozen=True, eq=False)
class TileSet:
    """One frame set's tiles for the compiled kernels.

    Attributes:
        frames: the n_cams ObjectFrames.
        images: TileImages: tiles (n_tiles, t, t) of every camera, camera after camera;
            the shared lookup grid; tile size; sensor sizes (n_cams, 2) (width, height).
        tile_cam: (n_tiles,) int64 camera of each tile.
        origins_px: (n_tiles, 2) int64 (u0, v0) of each tile [px].
        bounds: (n_cams + 1,) int64: camera c's tiles are bounds[c] .. bounds[c + 1] - 1.
        fill_dn: (n_cams,) float64 what an unsent pixel reads before any blob is
            modelled: the frame's background, rounded [DN].
    """

    frames: tuple
    images: TileImages
    tile_cam: np.ndarray
    origins_px: np.ndarray
    bounds: np.ndarray
    fill_dn: np.ndarray

    @property
    def n_cams(self) -> int:
        return len(self.frames)


def tile_set(frames: Sequence[ObjectFrame]) -> TileSet:
    """TileSet of n_cams >= 1 ObjectFrames of one tile size and a dtype uint8 or uint16;
    FrameError otherwise."""
    if len(frames) == 0:
        raise FrameError("tile_set: no frames")
    first = frames[0]
    if not isinstance(first, ObjectFrame):
        raise FrameError(f"expected ObjectFrames, found {type(first).__name__}")
    t = first.tile_px
    dtype = first.tiles.dtype
    if dtype not in (np.uint8, np.uint16):
        raise FrameError(f"object frame '{first.camera}': tiles {first.tiles.dtype}, expected"
                         " uint8 or uint16")
    n_cams = len(frames)
    sizes = np.empty((n_cams, 2), np.int64)
    counts = np.empty(n_cams, np.int64)
    fill = np.empty(n_cams)
    for c, fr in enumerate(frames):
        if not isinstance(fr, ObjectFrame):
            raise FrameError(f"expected ObjectFrames, found {type(fr).__name__}")
        if fr.tile_px != t or fr.tiles.dtype != dtype:
            raise FrameError(f"object frame '{fr.camera}': tiles {fr.tile_px} px {fr.tiles.dtype},"
                             f" expected {t} px {dtype} like '{first.camera}'")
        sizes[c] = fr.size_px
        counts[c] = len(fr.tiles)
        fill[c] = round(fr.background_dn)
    bounds = np.zeros(n_cams + 1, np.int64)
    np.cumsum(counts, out=bounds[1:])
    if bounds[-1]:
        tiles = np.concatenate([fr.tiles for fr in frames])
        origins = np.concatenate([fr.origins_px for fr in frames]).astype(np.int64)
    else:
        tiles, origins = np.zeros((0, t, t), dtype), np.zeros((0, 2), np.int64)
    lut = _lut(n_cams, int(-(-sizes[:, 1].max() // t)), int(-(-sizes[:, 0].max() // t)))
    return TileSet(tuple(frames), TileImages(tiles, lut, t, sizes),
                   np.repeat(np.arange(n_cams), counts), origins, bounds, fill)
