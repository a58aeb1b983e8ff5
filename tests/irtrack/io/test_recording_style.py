"""What a recording looks like: the display image, the framing of the 3-D and 2-D views."""

import numpy as np

from irtrack.io.recording_style import (
    DISPLAY_POOL,
    ROLE_COLORS,
    bounds_from_points,
    display_image,
    eye_from_points,
    role_style,
)
from irtrack.records.frames import ObjectFrame, object_frame_from_image


def blob_image(size=(640, 480), centre=(301.3, 202.7), sigma_px=1.0, peak_dn=200, bg_dn=8):
    """(h, w) uint8: a Gaussian LED blob of ~4 px on a flat background with a little noise."""
    w, h = size
    v, u = np.mgrid[0:h, 0:w]
    r2 = (u - centre[0]) ** 2 + (v - centre[1]) ** 2
    img = bg_dn + peak_dn * np.exp(-r2 / (2 * sigma_px**2))
    img = img + np.random.default_rng(0).normal(0.0, 1.5, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def test_display_image_keeps_a_small_blob_visible_on_black():
    """A 4 px blob: one quarter-resolution pixel at full white where it is, widened to 5 x 5
    display pixels (20 sensor px); the noisy background black."""
    img = blob_image()
    d = display_image(img)
    assert d.shape == (480 // DISPLAY_POOL, 640 // DISPLAY_POOL)
    assert d.max() == 255
    lit = np.argwhere(d > 0)
    np.testing.assert_allclose(lit.mean(axis=0), [202.7 / DISPLAY_POOL, 301.3 / DISPLAY_POOL],
                               atol=1.0)
    assert 9 <= len(lit) <= 36
    assert np.count_nonzero(d) / d.size < 0.002


def test_an_object_frame_is_reduced_as_its_full_image():
    """The tile-by-tile path gives the same display image as the frame pasted whole."""
    img = blob_image()
    frame = object_frame_from_image("cam0", img, threshold_dn=30, tile_px=8, background_dn=8)
    np.testing.assert_array_equal(display_image(frame), display_image(frame.to_image()))
    empty = ObjectFrame("cam0", (640, 480), 8, np.zeros((0, 2), np.int32),
                        np.zeros((0, 8, 8), np.uint8), 8.0)
    assert not display_image(empty).any()


def test_uint16_frames_are_stretched_to_uint8():
    img = blob_image().astype(np.uint16) * 16
    d = display_image(img)
    assert d.dtype == np.uint8 and d.max() == 255


def test_eye_looks_at_the_wing_from_above_its_trailing_edge_with_the_cameras_below():
    """A 1400 mm wing at z = 0 (wing box at x = -100, trailing edge at x = +200), cameras
    1.7 m below: the target lies between wing and cameras, nearer the wing; the eye is above
    the wing, on the trailing edge's side, 1.3 spans from the target."""
    y = np.linspace(-700, 700, 12)
    wing = np.vstack([np.column_stack([np.full(12, 200.0), y, np.zeros(12)]),
                      [[-100, -700, 0], [-100, 700, 0], [-100, 0, 0]]])
    cams = np.array([[800, 800, -1700], [-800, 800, -1700], [0, 0, -2000.0]])
    eye, target = eye_from_points(wing, wing[-3:], cams)
    assert -600 < target[2] < -200
    assert eye[2] > 500 and eye[0] > target[0]
    np.testing.assert_allclose(np.linalg.norm(eye - target), 1.3 * 1400, rtol=1e-9)


def test_camera_bounds_hold_the_projected_markers_with_a_margin():
    uv = np.array([[300.0, 400.0], [1700.0, 900.0], [np.nan, np.nan], [5000.0, 10.0]])
    (u0, u1), (v0, v1) = bounds_from_points(uv, (2048, 2048))
    assert u0 < 300 < 1700 < u1 <= 2048 and v0 < 400 < 900 < v1
    assert bounds_from_points(np.array([[-5.0, -5.0]]), (2048, 2048)) is None


def test_each_role_has_its_own_colour_and_a_name_that_says_it():
    styles = [role_style("z3", r) for r in ("reference", "measured", "true")]
    assert [s.name for s in styles] == ["z3 reference", "z3 measured", "z3 true"]
    assert len({s.color for s in styles}) == 3 == len(ROLE_COLORS)
    assert styles[2].width < styles[1].width  # the truth drawn thin
