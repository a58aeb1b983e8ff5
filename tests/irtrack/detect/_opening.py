"""The dense 2 x 2 opening: the reference the compiled openings (seeds.opened_seed_points,
the tile kernels' opened rows) are held to."""

import numpy as np


def opened_mask(bright: np.ndarray) -> np.ndarray:
    """2 x 2 opening of a bool (..., h, w) mask: union of the all-bright 2 x 2 blocks."""
    block = (bright[..., :-1, :-1] & bright[..., 1:, :-1]
             & bright[..., :-1, 1:] & bright[..., 1:, 1:])
    out = np.zeros_like(bright)
    out[..., :-1, :-1] |= block
    out[..., 1:, :-1] |= block
    out[..., :-1, 1:] |= block
    out[..., 1:, 1:] |= block
    return out
