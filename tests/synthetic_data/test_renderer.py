"""The LED renderer: truth, photometry, noise, object mode vs whole frames, speed-free."""

import dataclasses

import numpy as np
import pytest

from irtrack.records.camera import Camera, look_at_rotation
from irtrack.records.errors import ConfigError, ShapeError
from irtrack.records.frames import object_frame_from_image
from irtrack.records.rig import Rig
from synthetic_data.renderer import Renderer
from synthetic_data.sensor_model import SensorModel, pixel_values
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import (
    BASELINE_POSE,
    WingMotion,
    default_layout,
    led_normals_world,
    marker_positions_world,
)

LAYOUT = default_layout()
POINTS = marker_positions_world(LAYOUT, np.zeros(12))
NORMALS = led_normals_world(LAYOUT)


@pytest.fixture(scope="module")
def rig():
    return default_rig()


@pytest.fixture(scope="module")
def renderer(rig):
    return Renderer(rig, SensorModel(), seed=11)


@pytest.fixture(scope="module")
def clean(rig):
    return Renderer(rig, SensorModel().with_noise(0.0), seed=11)


def _centroids(img, uv, background, radius=8, floor_dn=None):
    """Intensity-weighted centroids (k, 2) of windows around uv (k, 2) [px]; with
    floor_dn, only the signal above background + floor_dn counts (noise-robust)."""
    g = img.astype(np.float64) - background
    if floor_dn is not None:
        g = np.clip(g - floor_dn, 0, None)
    out = []
    for u, v in uv:
        c, r = int(round(u)), int(round(v))
        win = g[r - radius:r + radius + 1, c - radius:c + radius + 1]
        yy, xx = np.mgrid[r - radius:r + radius + 1, c - radius:c + radius + 1]
        out.append([(win * xx).sum() / win.sum(), (win * yy).sum() / win.sum()])
    return np.array(out)


def _isolated(uv, min_px=20.0):
    d = np.linalg.norm(uv[:, None] - uv[None], axis=-1) + np.eye(len(uv)) * 1e9
    return d.min(axis=1) > min_px


def test_projection_equals_camera_project_for_every_substep(clean, rig):
    """The renderer's batched projection (irtrack.records.camera.project_camera_points over all
    cameras and exposure sub-steps at once) == Camera.project (itself ==
    cv2.projectPoints) to 1e-12 px, also with tangential distortion, k3 and skew;
    measured 0 px (the same stages). Its camera-frame points == world_to_camera.
    LEDs behind the cameras give NaN and no light."""
    truth = clean.truth(POINTS, NORMALS)
    for c, cam in enumerate(rig):
        np.testing.assert_allclose(truth.uv_px[c], cam.project(POINTS), atol=1e-12, rtol=0)
    odd = Rig(tuple(dataclasses.replace(
        cam, dist=np.array([-0.03, 0.01, 2e-4 * (i - 2), -1e-4 * i, 1e-3]),
        matrix=cam.matrix + np.array([[0.0, 0.4 * i, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
        for i, cam in enumerate(rig)))
    motion = np.stack([POINTS + [0.0, 3.0 * k, 0.0] for k in range(5)])  # (5, 27, 3)
    for r, cams in ((clean, rig), (Renderer(odd, SensorModel().with_noise(0.0), seed=1), odd)):
        uv, xc = r._project(motion)  # (n_cams, 5, 27, 2), (n_cams, 5, 27, 3)
        for c, cam in enumerate(cams):
            np.testing.assert_allclose(uv[c], cam.project(motion), atol=1e-12, rtol=0)
            np.testing.assert_allclose(xc[c], cam.world_to_camera(motion), atol=1e-12, rtol=0)
    behind = POINTS + np.array([0.0, 0.0, -5000.0])  # 3 m below the cameras
    t = clean.truth(behind, NORMALS)
    assert np.all(np.isnan(t.uv_px)) and not t.visible.any() and np.all(t.flux_dn == 0)


def test_every_led_seen_by_at_least_three_cameras_unsaturated(clean):
    """Baseline pose: every LED visible in all 5 cameras; peaks 104-228 DN, sigma
    1.26-1.43 px (measured)."""
    truth = clean.truth(POINTS, NORMALS)
    assert truth.visible.sum(axis=0).min() >= 3
    peak = truth.peak_dn[truth.visible]
    assert 80 < peak.min() and peak.max() < 245 and 150 < np.median(peak) < 230
    assert 1.0 <= truth.sigma_px.min() and truth.sigma_px.max() <= 2.0


@pytest.mark.medium
def test_noise_free_centroids_equal_the_truth(clean, rig):
    """Noise-free frames: centroid of each isolated blob = truth uv; measured max error
    0.015 px at 8 bits (pixel rounding; goal <= 0.02 px) and 7e-5 px at 16 bits (the
    blob model itself)."""
    fine = Renderer(rig, SensorModel(bit_depth=16, led_flux_dn=23500.0 * 256).with_noise(0.0),
                    seed=11)
    for rend, tol in ((clean, 0.02), (fine, 5e-4)):
        images, truth = rend.render_grayscale(0, POINTS, NORMALS)
        errors = []
        for c, img in enumerate(images):
            uv = truth.uv_px[c]
            ok = truth.visible[c] & _isolated(uv)
            errors.append(_centroids(img, uv[ok], rend.sensor.background_dn) - uv[ok])
        err = np.linalg.norm(np.concatenate(errors), axis=1)
        assert len(err) >= 100
        assert err.max() < tol


@pytest.mark.medium
def test_default_noise_centroids_within_a_tenth_of_a_pixel(renderer):
    """Default noise (read 2 DN, shot, hot pixels), centroid of the signal above 3 read-
    noise RMS: measured RMS 0.021 px over 4 frames (goal <= 0.1 px RMS); noise is
    really there (RMS > 0.005 px)."""
    errors = []
    for frame in range(4):
        images, truth = renderer.render_grayscale(frame, POINTS, NORMALS)
        for c, img in enumerate(images):
            uv = truth.uv_px[c]
            ok = truth.visible[c] & _isolated(uv)
            errors.append(_centroids(img, uv[ok], np.median(img[:64, :64]), 6, 6.0) - uv[ok])
    err = np.linalg.norm(np.concatenate(errors), axis=1)
    rms = float(np.sqrt(np.mean(err ** 2)))
    assert 0.005 < rms < 0.1


def _ring_origins(origins_px: np.ndarray, tile_px: int, size_px) -> np.ndarray:
    """(m, 2) origins of the tiles at origins_px and their 8 neighbours on the sensor,
    sorted by row then column (the renderer's order)."""
    w, h = size_px
    gx, gy = -(-w // tile_px), -(-h // tile_px)
    grid = np.zeros((gy, gx), bool)
    ty, tx = origins_px[:, 1] // tile_px, origins_px[:, 0] // tile_px
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            y, x = ty + dy, tx + dx
            ok = (y >= 0) & (x >= 0) & (y < gy) & (x < gx)
            grid[y[ok], x[ok]] = True
    rows, cols = np.nonzero(grid)
    return np.stack([cols, rows], axis=1) * tile_px


@pytest.mark.parametrize("guard", [False, True], ids=["tiles", "guard_ring"])
@pytest.mark.medium
def test_object_tiles_are_the_whole_frame_pixels(rig, guard):
    """Object mode == the tiles of the whole frame holding a pixel >= threshold (with
    the guard ring: and their 8 neighbours), bit for bit: default rig with ghosts and
    motion blur, a 3-camera 1000x750 12-bit rig whose grid does not divide the sensor,
    and two cameras of different sizes."""
    small = default_rig(3, (1000, 750))
    mixed = Rig((small[0], dataclasses.replace(small[1], size_px=(500, 333))))
    sensor = SensorModel(ghost_ratio=0.3, object_guard_ring=guard)
    r = Renderer(rig, sensor, seed=5)
    motion = np.stack([POINTS + [0.0, 3.0 * k, 0.0] for k in range(5)])  # 12 mm blur
    r16 = Renderer(small, SensorModel(bit_depth=12, led_flux_dn=23500.0 * 16,
                                      background_dn=128.0, read_noise_dn=8.0,
                                      object_tile_px=16, object_guard_ring=guard), seed=2)
    r_mixed = Renderer(mixed, SensorModel(object_guard_ring=guard), seed=4)
    for rend, pts in ((r, POINTS), (r, motion), (r16, POINTS), (r_mixed, POINTS)):
        for frame in (0, 7):
            images, t1 = rend.render_grayscale(frame, pts, NORMALS)
            objects, t2 = rend.render_object(frame, pts, NORMALS)
            np.testing.assert_array_equal(t1.uv_px, t2.uv_px)
            for img, obj in zip(images, objects, strict=True):
                ref = object_frame_from_image(obj.camera, img, rend.sensor.threshold_dn,
                                              obj.tile_px, rend.sensor.background_dn)
                assert len(obj.tiles) > 10
                assert obj.tiles.dtype == img.dtype
                want = (_ring_origins(ref.origins_px, obj.tile_px, obj.size_px) if guard
                        else ref.origins_px)
                assert len(want) > (2 * len(ref.origins_px) if guard else 0)
                np.testing.assert_array_equal(obj.origins_px, want)
                t = obj.tile_px
                h, w = img.shape
                padded = np.zeros((h + t, w + t), img.dtype)  # beyond the sensor: 0
                padded[:h, :w] = img
                blocks = np.stack([padded[v:v + t, u:u + t] for u, v in want])
                np.testing.assert_array_equal(obj.tiles, blocks)
                above = img >= rend.sensor.threshold_dn
                np.testing.assert_array_equal(obj.to_image()[above], img[above])


@pytest.mark.medium
def test_same_seed_same_bytes_and_noise_varies_per_frame(rig, renderer):
    again = Renderer(rig, SensorModel(), seed=11)
    a, _ = renderer.render_grayscale(3, POINTS, NORMALS)
    b, _ = again.render_grayscale(3, POINTS, NORMALS)
    for x, y in zip(a, b, strict=True):
        assert x.tobytes() == y.tobytes()
    c, _ = renderer.render_grayscale(4, POINTS, NORMALS)
    other, _ = Renderer(rig, SensorModel(), seed=12).render_grayscale(3, POINTS, NORMALS)
    assert np.mean(a[0] != c[0]) > 0.5 and np.mean(a[0] != other[0]) > 0.5
    assert np.mean(a[0] != a[1]) > 0.5  # cameras do not share noise
    r, col, dn = renderer.hot_pixels[0]
    assert 5 <= len(r) <= 30  # a few: 3 per megapixel
    hot = dn > 40  # fixed pattern: the bright hot pixels stand out in every frame
    assert np.all(a[0][r[hot], col[hot]] > 40) and np.all(c[0][r[hot], col[hot]] > 40)


@pytest.mark.medium
def test_background_and_noise_statistics(rig, renderer):
    """Unlit pixels: mean 8 DN, RMS 2 DN (read noise; measured 8.00 / 2.02 DN); a lit
    pixel's variance over 300 frames is read^2 + gain * signal + 1/12 (shot noise and
    rounding): measured 10.6 DN^2 against 11.0 predicted over the 8 pixels > 100 DN
    (ratio 0.96), 2.5 x the read-noise variance."""
    images, _ = renderer.render_grayscale(0, POINTS[:0], NORMALS[:0])
    bg = images[0][:512, :512].astype(np.float64)
    assert abs(bg.mean() - 8.0) < 0.05 and abs(bg.std() - np.sqrt(4.0 + 1 / 12)) < 0.05
    # one LED, 300 frames in object mode: per-pixel variance against the noise model
    one, normal = POINTS[3:4], NORMALS[3:4]
    clean_img = Renderer(rig, renderer.sensor.with_noise(0.0), seed=11).render_grayscale(
        0, one, normal)[0][0].astype(np.float64) - 8.0
    truth = renderer.truth(one, normal)
    u, v = np.rint(truth.uv_px[0, 0]).astype(int)
    stack = []
    for frame in range(300):
        img = renderer.render_object(frame, one, normal)[0][0].to_image()
        stack.append(img[v - 3:v + 4, u - 3:u + 4].astype(np.float64))
    stack = np.array(stack)
    signal = clean_img[v - 3:v + 4, u - 3:u + 4]
    predicted = 4.0 + 0.05 * signal + 1 / 12
    measured = stack.var(axis=0)
    np.testing.assert_allclose(stack.mean(axis=0), 8.0 + signal, atol=1.2)
    bright = signal > 100
    assert bright.sum() >= 4
    ratio = measured[bright] / predicted[bright]
    assert 0.75 < ratio.mean() < 1.25  # 300 samples: variance known to ~8 %
    assert measured[bright].mean() > 1.8 * (4.0 + 1 / 12)  # shot noise is there


def _single_camera_rig(width=512):
    K = np.array([[1000.0, 0, (width - 1) / 2], [0, 1000.0, (width - 1) / 2], [0, 0, 1]])
    cams = [Camera.from_pose(f"c{i}", (width, width), K,
                             look_at_rotation((x, 0.0, -2000.0), (x, 0.0, 0.0), (1, 0, 0)),
                             (x, 0.0, -2000.0)) for i, x in enumerate((0.0, 300.0))]
    return Rig(tuple(cams))


def test_photometry_inverse_square_emission_cone_and_saturation():
    """Flux ~ 1 / distance^2 and cos^m of the emission angle; dark beyond the cone;
    saturated (255) only when the power is raised."""
    rig = _single_camera_rig()
    sensor = SensorModel().with_noise(0.0)
    r = Renderer(rig, sensor, seed=0)
    down = np.array([[0.0, 0.0, -1.0]])
    near = r.truth([[0.0, 0.0, 0.0]], down)
    far = r.truth([[0.0, 0.0, 1000.0]], down)  # 3 m instead of 2 m
    assert far.flux_dn[0, 0] / near.flux_dn[0, 0] == pytest.approx((2000 / 3000) ** 2,
                                                                    rel=1e-12)
    angle = np.deg2rad(40.0)
    tilted = r.truth([[0.0, 0.0, 0.0]], [[np.sin(angle), 0.0, -np.cos(angle)]])
    m = sensor.emission_exponent
    assert m == pytest.approx(1.0)  # half power at 60 deg: Lambertian
    assert tilted.flux_dn[0, 0] / near.flux_dn[0, 0] == pytest.approx(np.cos(angle) ** m)
    away = r.truth([[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])  # emits away from the cameras
    assert not away.visible.any() and np.all(away.flux_dn == 0)
    img = r.render_grayscale(0, [[0.0, 0.0, 0.0]], down)[0][0]
    assert 100 < img.max() < 255
    hot = Renderer(rig, SensorModel(led_intensity=1.0).with_noise(0.0), seed=0)
    img = hot.render_grayscale(0, [[0.0, 0.0, 0.0]], down)[0][0]
    assert img.max() == 255 and np.count_nonzero(img == 255) >= 5


def test_motion_blur_streak_centroid_and_length():
    """An LED moving 20 px during the exposure: centroid = mean of the sub-step
    projections (measured error 0.002 px), streak variance = sigma^2 + L^2 / 12."""
    rig = _single_camera_rig()
    r = Renderer(rig, SensorModel(led_intensity=1.0).with_noise(0.0), seed=0)
    n = 41
    y_mm = np.linspace(-20.0, 20.0, n)  # 40 mm at 2 m, f = 1000 px: 20 px
    pts = np.stack([np.zeros(n), y_mm, np.zeros(n)], axis=1)[:, None, :]
    images, truth = r.render_grayscale(0, pts, None)
    img = images[0].astype(np.float64) - 8.0
    u, v = truth.uv_px[0, 0]
    yy, xx = np.mgrid[: img.shape[0], : img.shape[1]]
    w = img.sum()
    cu, cv = (img * xx).sum() / w, (img * yy).sum() / w
    assert abs(cu - u) < 0.02 and abs(cv - v) < 0.02
    d = np.stack([xx - cu, yy - cv])
    cov = np.einsum("iab,jab,ab->ij", d, d, img) / w
    minor, major = np.linalg.eigvalsh(cov)
    sigma = truth.sigma_px[0, 0]
    length = 20.0  # n evenly spaced sub-steps over L: variance L^2 (n + 1) / (12 (n - 1))
    assert minor == pytest.approx(sigma ** 2, rel=0.03)
    assert major == pytest.approx(sigma ** 2 + length ** 2 * (n + 1) / (12 * (n - 1)),
                                  rel=0.03)


def test_close_leds_merge_into_one_blob():
    """Two LEDs 4 mm apart (2 px at 2 m, f = 1000 px) make one connected blob; 40 mm
    apart, two."""
    import cv2

    rig = _single_camera_rig()
    r = Renderer(rig, SensorModel().with_noise(0.0), seed=0)
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    img = r.render_grayscale(0, pts, np.array([[0, 0, -1.0]] * 2))[0][0]
    n, _ = cv2.connectedComponents((img >= 40).astype(np.uint8))
    assert n - 1 == 1
    apart = r.render_grayscale(0, pts * 10, np.array([[0, 0, -1.0]] * 2))[0][0]
    n, _ = cv2.connectedComponents((apart >= 40).astype(np.uint8))
    assert n - 1 == 2


@pytest.mark.medium
def test_ghosts_appear_at_the_point_reflection(rig):
    """A lens ghost lies at 2 * principal point - uv with ghost_ratio of the flux."""
    r = Renderer(rig, SensorModel(ghost_ratio=0.3).with_noise(0.0), seed=0)
    one, normal = POINTS[:1], NORMALS[:1]
    images, truth = r.render_grayscale(0, one, normal)
    cam = rig[1]
    ghost = 2 * cam.matrix[:2, 2] - truth.uv_px[1, 0]
    c = _centroids(images[1], ghost[None], 8.0)[0]
    np.testing.assert_allclose(c, ghost, atol=0.05)
    g = images[1].astype(float) - 8.0
    u, v = np.rint(ghost).astype(int)
    ghost_flux = g[v - 9:v + 10, u - 9:u + 10].sum()
    assert ghost_flux == pytest.approx(0.3 * truth.flux_dn[1, 0], rel=0.05)


@pytest.mark.medium
def test_pixel_values_model_and_bad_input(rig, renderer):
    s = SensorModel()
    z = np.array([0.0, 1.0, -1.0, 0.0], np.float32)
    sig = np.array([0.0, 0.0, 100.0, 1000.0])
    out = pixel_values(sig, z, s)
    expected = [8, 10, round(108 - np.sqrt(4 + 5.0)), 255]
    np.testing.assert_array_equal(out, expected)
    assert out.dtype == np.uint8
    with pytest.raises(ConfigError, match="frame_index"):
        renderer.render_object(-1, POINTS, NORMALS)
    with pytest.raises(ShapeError, match=r"\(n_leds, 3\)"):
        renderer.render_grayscale(0, POINTS[:, :2], NORMALS)
    with pytest.raises(ShapeError, match="led_normals_world"):
        renderer.render_object(0, POINTS, NORMALS[:5])
    with pytest.raises(ConfigError, match="read_noise_dn"):
        SensorModel(read_noise_dn=-1.0)
    with pytest.raises(ConfigError, match="led_intensity"):
        SensorModel(led_intensity=1.5)
    with pytest.raises(ConfigError, match="within the background noise"):
        Renderer(rig, SensorModel(object_threshold_dn=12.0), seed=0)
    with pytest.raises(ConfigError, match="seed"):
        Renderer(rig, SensorModel(), seed=-3)
    with pytest.raises(ConfigError, match="unknown sensor key"):
        SensorModel.from_dict({"gain": 1.0})


def test_sensor_toml_round_trip(tmp_path):
    import tomli_w

    s = SensorModel(read_noise_dn=3.0, ghost_ratio=0.2, hot_pixel_dn=(30.0, 90.0))
    with open(tmp_path / "sensor.toml", "wb") as f:
        tomli_w.dump({"sensor": s.to_dict()}, f)
    back = SensorModel.load(tmp_path / "sensor.toml")
    assert back == SensorModel(**{**s.to_dict(), "hot_pixel_dn": (30.0, 90.0)})
    assert back.threshold_dn == s.threshold_dn
    assert SensorModel().with_noise(2.0).read_noise_dn == 4.0
    assert SensorModel().with_noise(0.0).hot_pixels_per_megapixel == 0.0


def test_wing_motion_moves_blobs_consistently(clean, rig):
    """The morphing/vibrating wing: truth follows the pose, frames stay consistent."""
    pose = WingMotion(pitch_amplitude_deg=1.0, heave_amplitude_mm=2.0).pose_at(0.01)
    pts = marker_positions_world(LAYOUT, np.full(12, 3.0), pose)
    truth = clean.truth(pts, led_normals_world(LAYOUT, pose))
    base = clean.truth(POINTS, NORMALS)
    moved = np.linalg.norm(truth.uv_px - base.uv_px, axis=-1)
    assert moved.min() > 0.1 and truth.visible.sum(axis=0).min() >= 3
    assert BASELINE_POSE.r_BC_mm.shape == (3,)
