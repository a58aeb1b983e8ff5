"""Image inputs: a whole grey-level frame, or an object-mode frame.

Object mode (like an IR mocap camera's): only the tiles of the sensor that hold
LED light (a pixel >= the object threshold) are sent, optionally with a guard ring:
the 8 neighbour tiles of every such tile too (synthetic_data's
`SensorModel.object_guard_ring`), so that the pixels around a blob, down to the
background, are real and a tracking window (<= tile_px px from a lit pixel) needs no
imputation. Tiles are `tile_px` x `tile_px` blocks on a fixed grid (origins are
multiples of `tile_px`), so they never overlap, and their pixels are exactly those
of the whole frame that the same model would render; all other pixels are the
background. A blob may span several adjacent tiles. Detection does not need to be
told which kind of frame it gets: it imputes only pixels that were not sent.

`object_frame_from_image` turns a whole frame (height, width) into the object frame a
camera would send for it: what a real camera's whole frames need to be tracked the
object-mode way, and what synthetic_data's `Renderer.render_object` returns for the
same frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irtrack.records.errors import FrameError, ShapeError


@dataclass(frozen=True, eq=False)
class ObjectFrame:
    """Sparse tiles of one camera's frame.

    Attributes:
        camera: camera name.
        size_px: (width, height) of the full sensor.
        tile_px: tile edge length [px].
        origins_px: (n, 2) int32 top-left (u0, v0) of each tile, multiples of tile_px.
        tiles: (n, tile_px, tile_px) pixel values (uint8 or uint16) of each tile.
        background_dn: grey level of pixels outside the tiles [DN].
    """

    camera: str
    size_px: tuple[int, int]
    tile_px: int
    origins_px: np.ndarray
    tiles: np.ndarray
    background_dn: float = 0.0

    def __post_init__(self):
        origins = np.asarray(self.origins_px, dtype=np.int32).reshape(-1, 2)
        tiles = np.asarray(self.tiles)
        if tiles.ndim != 3 or tiles.shape[0] != len(origins) or tiles.shape[1:] != (
                self.tile_px, self.tile_px):
            raise FrameError(
                f"ObjectFrame '{self.camera}': tiles expected ({len(origins)}, {self.tile_px},"
                f" {self.tile_px}) but found {tiles.shape}"
            )
        if np.any(origins % self.tile_px):
            raise FrameError(f"ObjectFrame '{self.camera}': tile origins must be on the grid")
        object.__setattr__(self, "origins_px", origins)
        object.__setattr__(self, "tiles", tiles)

    def to_image(self) -> np.ndarray:
        """The full (height, width) frame: tiles pasted on the background."""
        w, h = self.size_px
        img = np.full((h, w), round(self.background_dn), dtype=self.tiles.dtype)
        t = self.tile_px
        for (u0, v0), tile in zip(self.origins_px, self.tiles, strict=True):
            hh, ww = min(t, h - v0), min(t, w - u0)
            img[v0 : v0 + hh, u0 : u0 + ww] = tile[:hh, :ww]
        return img


def object_frame_from_image(camera: str, image: np.ndarray, threshold_dn: float,
                            tile_px: int = 8, background_dn: float = 0.0) -> ObjectFrame:
    """Object-mode frame of a whole image: the grid tiles holding a pixel >= threshold.

    image (height, width) uint8 or uint16 -> ObjectFrame of `camera`; threshold_dn and
    background_dn [DN], tile_px [px]; tile pixels beyond the sensor edge are 0.
    """
    image = np.asarray(image)
    if image.ndim != 2:
        raise ShapeError(f"image: expected shape (height, width) but found {image.shape}")
    h, w = image.shape
    t = int(tile_px)
    nty, ntx = -(-h // t), -(-w // t)
    padded = np.zeros((nty * t, ntx * t), dtype=image.dtype)
    padded[:h, :w] = image
    blocks = padded.reshape(nty, t, ntx, t).transpose(0, 2, 1, 3)
    hit = blocks.max(axis=(2, 3)) >= threshold_dn
    ty, tx = np.nonzero(hit)
    origins = np.stack([tx * t, ty * t], axis=1).astype(np.int32)
    return ObjectFrame(camera, (w, h), t, origins, blocks[ty, tx].copy(), background_dn)
