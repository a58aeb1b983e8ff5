"""Object frames: the tiles a camera in object mode sends for a whole frame."""

import numpy as np
import pytest

from irtrack.records.errors import ShapeError
from irtrack.records.frames import object_frame_from_image


def test_object_frame_from_image_keeps_the_lit_grid_tiles():
    """A 20 x 13 frame on an 8 px grid (edge tiles cut by the sensor): exactly the tiles
    holding a pixel >= threshold are sent, their pixels are the frame's (0 beyond the
    edge), and to_image() gives back every pixel of those tiles."""
    img = np.full((13, 20), 8, np.uint8)
    img[2, 3] = 50  # tile (0, 0)
    img[12, 19] = 60  # corner tile (1, 2): 5 x 4 pixels on the sensor
    img[9, 9] = 39  # below the threshold
    frame = object_frame_from_image("c0", img, 40.0, tile_px=8, background_dn=8.0)
    np.testing.assert_array_equal(frame.origins_px, [[0, 0], [16, 8]])
    np.testing.assert_array_equal(frame.tiles[0], img[:8, :8])
    np.testing.assert_array_equal(frame.tiles[1][:5, :4], img[8:, 16:])
    assert not frame.tiles[1][5:].any() and not frame.tiles[1][:, 4:].any()
    back = frame.to_image()
    np.testing.assert_array_equal(back[:8, :8], img[:8, :8])
    np.testing.assert_array_equal(back[8:, 16:], img[8:, 16:])
    assert back[9, 9] == 8 and frame.size_px == (20, 13)
    with pytest.raises(ShapeError, match=r"\(height, width\)"):
        object_frame_from_image("c0", img[None], 40.0)
