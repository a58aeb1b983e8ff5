"""Bright pixels and their opening (irtrack.detect.seeds): the sparse opening equals the
dense one; hot pixels fail it."""

import numpy as np
import pytest

from irtrack.detect.full_frame import detect_image
from irtrack.detect.levels import DetectorConfig, Levels
from irtrack.detect.seeds import bright_points

from ._blobs import nearest, render
from ._opening import opened_mask


def test_sparse_opening_equals_the_dense_opening():
    """The even-row seeds + 5 x 3 neighbourhoods give exactly the pixels of a dense
    2 x 2 opening, each once, on 200 random masks (borders included)."""
    rng = np.random.default_rng(13)
    levels = Levels(0.0, 1.0, 50.0, 255.0)
    cfg = DetectorConfig(max_bright_fraction=1.0)
    for _ in range(200):
        h, w = rng.integers(8, 40, 2)
        img = ((rng.random((h, w)) < rng.uniform(0.1, 0.7)) * 100).astype(np.uint8)
        got = bright_points(img, levels, cfg, "cam0")
        assert len(np.unique(got)) == len(got)
        np.testing.assert_array_equal(np.sort(got), np.flatnonzero(opened_mask(img > 50)))


@pytest.mark.slow
def test_recall_and_no_false_detections_with_hot_pixels():
    """A 2048 x 2048 frame, 27 LEDs of peak 45-230 DN and 40 hot pixels (20-120 DN):
    every LED found within 0.15 px, no false detection (hot pixels fail the opening)."""
    rng = np.random.default_rng(3)
    n_fp = 0
    for _ in range(2):
        uv = rng.uniform(30, 2018, (27, 2))
        img = render((2048, 2048), uv, rng.uniform(1.2, 1.6, 27), rng.uniform(45, 230, 27),
                     rng, hot=40)
        det = detect_image(img, "cam0")
        d, _ = nearest(uv, det.uv_px)
        assert d.max() < 0.15
        n_fp += int((nearest(det.uv_px, uv)[0] > 3).sum())
    assert n_fp == 0
