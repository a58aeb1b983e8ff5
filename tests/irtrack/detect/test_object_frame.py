"""Object-mode detection (irtrack.detect.object_frame): the renderer's tiles give the
full frame's centroids."""

import math

import numpy as np

from irtrack.detect.full_frame import detect_image
from irtrack.detect.object_frame import detect_object_frame

from ._blobs import nearest


def test_object_mode_gives_the_full_frame_centroids():
    """Object-mode tiles of the renderer go through the same centroid code: the same
    LEDs, centroids within 0.04 px of the full frame's and RMS <= 0.03 px from the
    truth. Unsent tiles drop the faint rim of a blob; the imputation of those pixels
    from the blob model brings the worst difference from 0.100 to 0.022 px and the RMS
    from 0.030 to 0.018 px (full frame 0.018 px; 5 cameras, 3 frames)."""
    from synthetic_data import wing
    from synthetic_data.renderer import Renderer
    from synthetic_data.smartx_rig import default_rig

    rig = default_rig(n_cameras=3)
    renderer = Renderer(rig, seed=6)
    layout = wing.default_layout()
    points = wing.marker_positions_world(layout, np.zeros(12), wing.BASELINE_POSE)
    normals = wing.led_normals_world(layout)
    images, truth = renderer.render_grayscale(0, points, normals)
    objects, _ = renderer.render_object(0, points, normals)
    errs = []
    for c in range(3):
        full = detect_image(images[c], rig.names[c])
        obj = detect_object_frame(objects[c])
        assert obj.camera == rig.names[c] and len(obj) == len(full)
        d, _ = nearest(full.uv_px, obj.uv_px)
        assert d.max() < 0.04
        t = truth.uv_px[c][truth.visible[c]]
        errs.append(nearest(t, obj.uv_px)[0])
    assert math.sqrt(np.mean(np.concatenate(errs) ** 2)) <= 0.03
