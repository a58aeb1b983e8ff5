"""Merged blobs (irtrack.detect.merged): touching pairs split, too-close pairs flagged,
single and large blobs left whole."""

import math

import numpy as np
import pytest

from irtrack.detect.full_frame import detect_image
from irtrack.records.detections import FLAG_MERGED, FLAG_SATURATED, FLAG_SPLIT

from ._blobs import grid_blobs, nearest, render


@pytest.mark.parametrize("separation_sigma", [2.0, 2.5, 3.0, 4.0])
def test_merged_pairs_are_split(separation_sigma):
    """Touching pairs >= 2 sigma apart (sigma 1.5 px, equal and 2:1 peaks): split into
    two observations flagged merged|split, both within 0.2 px. Measured worst 0.072 px
    over all separations, ratios and angles."""
    rng = np.random.default_rng(4)
    sigma = 1.5
    for ratio in (1.0, 0.5):
        for angle in (0.0, 0.7, 1.9):
            c = np.array([60.3, 58.7])
            e = np.array([math.cos(angle), math.sin(angle)]) * separation_sigma * sigma / 2
            uv = np.stack([c + e, c - e])
            img = render((120, 120), uv, sigma, np.array([200.0, 200.0 * ratio]), rng)
            det = detect_image(img, "cam0")
            assert len(det) == 2, (separation_sigma, ratio, angle, det.uv_px)
            assert np.all(det.flags & FLAG_MERGED) and np.all(det.flags & FLAG_SPLIT)
            d, j = nearest(uv, det.uv_px)
            assert d.max() <= 0.2 and len(set(j)) == 2


def test_pair_too_close_to_split_is_flagged_never_silent():
    """Pairs 1.5 sigma apart are never reported as one unflagged blob."""
    rng = np.random.default_rng(5)
    for angle in (0.0, 1.0, 2.0):
        c = np.array([40.0, 40.0])
        e = np.array([math.cos(angle), math.sin(angle)]) * 1.5 * 1.5 / 2
        img = render((80, 80), np.stack([c + e, c - e]), 1.5, 200.0, rng)
        det = detect_image(img, "cam0")
        assert len(det) >= 1 and np.all(det.flags & FLAG_MERGED)


def test_single_blobs_are_not_split():
    """200 noisy single blobs of sigma 1.0-1.8 px: none flagged merged."""
    rng = np.random.default_rng(6)
    uv = grid_blobs(rng, 14, 30)
    img = render((450, 450), uv, rng.uniform(1.0, 1.8, len(uv)), rng.uniform(60, 230, len(uv)),
                 rng)
    det = detect_image(img, "cam0")
    assert len(det) == len(uv)
    assert not np.any(det.flags & FLAG_MERGED)


def test_large_saturated_blob_is_one_observation():
    """A very bright blob (sigma 3 px, wider than the centroid window) gives one
    observation, saturated, within 0.1 px, not a merged pair."""
    rng = np.random.default_rng(8)
    uv = np.array([[60.2, 61.6]])
    det = detect_image(render((120, 120), uv, 3.0, 2000.0, rng), "cam0")
    assert len(det) == 1 and det.flags[0] & FLAG_SATURATED and not det.flags[0] & FLAG_MERGED
    assert np.linalg.norm(det.uv_px[0] - uv[0]) < 0.1
