"""IR LED renderer: the frames a rig of IR mocap cameras would record.

`Renderer(rig, sensor, seed)` takes calibrated cameras (irtrack.records.rig.Rig, any count and
resolutions) and a SensorModel, and gives, for LED positions in the world [mm]:
- `render_grayscale` -> whole frames, (height, width) uint8 (uint16 above 8 bits);
- `render_object` -> `ObjectFrame`s: only the tile_px x tile_px tiles of the fixed grid
  that hold a pixel >= the object threshold (with `object_guard_ring` also their 8
  neighbours), like a camera in object mode; a tile's pixels are bit-identical to the
  same pixels of the whole frame, so detection on either gives the same centroids;
- `truth` -> `RenderTruth`: where and how bright each blob is, without drawing it.

It composes the stages, each in its own module:
- geometry (here): world -> camera frame, then `irtrack.records.camera.project_camera_points`
  (the OpenCV model of `Camera.project`) for every exposure sub-step;
- photometry and PSF (synthetic_data.optics): flux, blob sigma, peak, lens ghosts;
- noise (synthetic_data.noise_bank): a seeded bank of standard normals shifted per
  (camera, frame), the unlit background it implies, fixed hot pixels;
- tiles (synthetic_data.tiles): the signal of every tile a blob touches, sensor values
  through `synthetic_data.sensor_model.pixel_values` (or its fused object-mode twin),
  the guard ring.
A frame thus costs one block copy of the precomputed background plus the tiles the
LEDs touch, never a full-frame random draw.

Motion blur: pass (n_substeps, n_leds, 3) positions evenly spread over the exposure;
each sub-step draws 1 / n_substeps of the flux (synthetic_data.dataset picks n_substeps
so that sub-steps are <= 0.2 px apart).

Arrays: uv_px (n_cams, n_leds, 2) OpenCV pixels (u, v) = (column, row), centre of the
top-left pixel at (0, 0); NaN marks an LED behind a camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irtrack.records.camera import project_camera_points, rotation_from_rodrigues
from irtrack.records.errors import ConfigError, ShapeError
from irtrack.records.frames import ObjectFrame
from irtrack.records.rig import Rig
from synthetic_data.noise_bank import NoiseBank
from synthetic_data.optics import Optics
from synthetic_data.sensor_model import SensorModel, pixel_values
from synthetic_data.tiles import TileGrid, guard_ring, object_tile_values


@dataclass(frozen=True, eq=False)
class RenderTruth:
    """What each camera sees of each LED in one frame (noise-free).

    Attributes:
        uv_px: (n_cams, n_leds, 2) centroid of the LED's noise-free blob (the mean of
            its projected sub-exposure positions, which draw equal flux) [px]; NaN if
            behind the camera.
        visible: (n_cams, n_leds) bool, the LED makes a blob on the sensor whose peak is
            >= visible_min_peak_dn above background.
        peak_dn: (n_cams, n_leds) noise-free blob peak above background (blob centred on
            a pixel, before saturation) [DN], `Optics.peak_dn`; 0 where no light.
        flux_dn: (n_cams, n_leds) total blob signal [DN].
        sigma_px: (n_cams, n_leds) blob sigma [px].
        depth_mm: (n_cams, n_leds) LED depth along each optical axis [mm]; NaN behind.
    """

    uv_px: np.ndarray
    visible: np.ndarray
    peak_dn: np.ndarray
    flux_dn: np.ndarray
    sigma_px: np.ndarray
    depth_mm: np.ndarray


class Renderer:
    """Renders a rig's frames of point-like IR LEDs.

    Args:
        rig: the cameras (any count >= 2, any resolutions).
        sensor: SensorModel (the same for every camera).
        seed: integer >= 0; noise, hot pixels and per-frame noise offsets derive from it.

    Building a renderer draws the noise bank (one standard normal per pixel of the
    largest sensor) and the background it implies; a frame then computes only the
    tiles the LEDs reach (a whole frame pastes them on a copy of that background;
    benchmarks/bench_render.py measures both outputs).

    Attributes:
        hot_pixels: per camera, (rows (k,), cols (k,), dark signal (k,) [DN]).
        noise: the NoiseBank; optics: the Optics; grid: the TileGrid.
    """

    def __init__(self, rig: Rig, sensor: SensorModel | None = None, seed: int = 0):
        if int(seed) != seed or seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, found {seed!r}")
        self.sensor = SensorModel() if sensor is None else sensor
        self.seed = int(seed)
        self.move_cameras(rig)
        cams = rig.cameras
        self.n_cams = len(cams)
        self.sizes_px = np.array([c.size_px for c in cams], dtype=np.int64)  # (n, 2) w, h
        # intrinsics (n_cams, 1) against (n_cams, points) of one batched projection
        K = np.stack([c.matrix for c in cams])  # (n, 3, 3)
        self._intrinsics = (K[:, 0, 0, None], K[:, 1, 1, None], K[:, 0, 2, None],
                            K[:, 1, 2, None])  # fx, fy, cx, cy
        self._skew = K[:, 0, 1, None]
        dist = np.stack([c.dist for c in cams])  # (n, 5)
        self._dist = tuple(dist[:, i, None] for i in range(5))  # k1 k2 p1 p2 k3, (n, 1)
        self._uv_max = self.sizes_px[:, None, :] - 0.5  # (n, 1, 2)

        self.optics = Optics.for_cameras(0.5 * (K[:, 0, 0] + K[:, 1, 1]), K[:, :2, 2],
                                         self.sensor)
        self.noise = NoiseBank(self.sizes_px, self.sensor, self.seed)
        self.hot_pixels = self.noise.hot_pixels
        self._threshold = self.sensor.threshold_dn
        self._signal_min = self.noise.min_signal_reaching(self._threshold)
        self.grid = TileGrid(self.sizes_px, self.sensor.object_tile_px, self.hot_pixels)

    def move_cameras(self, rig: Rig) -> None:
        """Draw from now on with the poses of `rig` (the same cameras and intrinsics: a
        knocked camera, synthetic_data.smartx_rig.bumped_rig); noise and optics unchanged."""
        if hasattr(self, "rig") and (rig.names != self.rig.names or not all(
                np.array_equal(a.matrix, b.matrix) and np.array_equal(a.dist, b.dist)
                for a, b in zip(rig, self.rig, strict=True))):
            raise ConfigError("move_cameras: the rig must have the renderer's cameras and"
                              " intrinsics; only poses may change")
        self.rig = rig
        # stacked poses for one batched projection: x_cam = X @ R^T + t
        R = np.stack([rotation_from_rodrigues(c.rvec) for c in rig.cameras])  # (n, 3, 3)
        self._Rt = np.ascontiguousarray(R.transpose(0, 2, 1))
        self._t = np.stack([c.tvec_mm for c in rig.cameras])  # (n, 3)

    # ---------------------------------------------------------- geometry + photometry
    def _project(self, points: np.ndarray):
        """(s, n, 3) world [mm] -> uv (c, s, n, 2) [px], camera-frame points (c, s, n, 3)."""
        n_sub, n = points.shape[:2]
        xc = np.matmul(points.reshape(1, -1, 3), self._Rt) + self._t[:, None, :]
        uv = project_camera_points(xc, *self._intrinsics, self._dist, self._skew)
        return uv.reshape(self.n_cams, n_sub, n, 2), xc.reshape(self.n_cams, n_sub, n, 3)

    def _as_substeps(self, points_world_mm) -> np.ndarray:
        p = np.asarray(points_world_mm, dtype=np.float64)
        if p.ndim == 2:
            p = p[None]
        if p.ndim != 3 or p.shape[-1] != 3 or p.shape[0] < 1:
            raise ShapeError(
                "points_world_mm: expected shape (n_leds, 3) or (n_substeps, n_leds, 3)"
                f" but found {np.shape(points_world_mm)}"
            )
        return p

    def truth(self, points_world_mm: np.ndarray,
              led_normals_world: np.ndarray | None = None) -> RenderTruth:
        """Projected blobs of one frame without drawing them (see `RenderTruth`).

        points_world_mm: (n_leds, 3), or (n_substeps, n_leds, 3) positions sampled evenly
            over the exposure (motion blur) [mm].
        led_normals_world: (n_leds, 3) unit emission axes, or None for isotropic LEDs.
        """
        return self._truth(self._as_substeps(points_world_mm), led_normals_world)[0]

    def _truth(self, p: np.ndarray, normals, hidden=None):
        """(RenderTruth, uv of every sub-step (c, s, n, 2) [px]) of positions p (s, n, 3);
        hidden (c, n) bool: no light of those LEDs reaches those cameras."""
        n_sub, n_leds = p.shape[:2]
        uv_sub, xc_sub = self._project(p)  # (c, s, n, 2), (c, s, n, 3)
        xc = xc_sub[:, 0] if n_sub == 1 else xc_sub.mean(axis=1)  # (c, n, 3)
        in_front = np.all(xc_sub[..., 2] > 0, axis=1) if n_sub > 1 else xc[..., 2] > 0
        axes = None
        if normals is not None:
            normals = np.asarray(normals, dtype=np.float64)
            if normals.shape != (n_leds, 3):
                raise ShapeError(f"led_normals_world: expected shape ({n_leds}, 3) but"
                                 f" found {normals.shape}")
            axes = np.matmul(normals, self._Rt)  # (c, n, 3) in each camera frame
        flux = self.optics.flux_dn(xc, axes, in_front)
        if hidden is not None:
            flux = np.where(hidden, 0.0, flux)
        depth = np.where(in_front, xc[..., 2], np.nan)
        sigma = self.optics.sigma_px(depth, in_front)
        uv = uv_sub[:, 0] if n_sub == 1 else uv_sub.mean(axis=1)  # equal flux per sub-step
        peak = self.optics.peak_dn(flux, sigma, uv_sub)
        on_sensor = np.all((uv >= -0.5) & (uv <= self._uv_max), axis=-1)  # NaN -> False
        visible = on_sensor & (peak >= self.sensor.visible_min_peak_dn)
        return RenderTruth(uv, visible, peak, flux, sigma, depth), uv_sub

    def _signal_tiles(self, truth: RenderTruth, uv_sub: np.ndarray, min_signal: float = 0.0):
        """(keys (n,), signal (n, t, t) float32 [DN]) of the tiles the lit blobs, their
        ghosts and the hot pixels touch (`TileGrid.signal_tiles`)."""
        cam, led = np.nonzero(truth.flux_dn > 0)
        uv = uv_sub.transpose(0, 2, 1, 3)[cam, led]  # (m, n_sub, 2)
        blobs = self.optics.with_ghosts(cam, uv, truth.flux_dn[cam, led],
                                        truth.sigma_px[cam, led])
        return self.grid.signal_tiles(*blobs, self.optics, min_signal)

    # ---------------------------------------------------------- whole frames
    def render_grayscale(self, frame_index: int, points_world_mm: np.ndarray,
                         led_normals_world: np.ndarray | None = None,
                         hidden: np.ndarray | None = None
                         ) -> tuple[list[np.ndarray], RenderTruth]:
        """Whole frames of every camera.

        Args:
            frame_index: integer >= 0; selects the noise of this frame.
            points_world_mm: (n_leds, 3), or (n_substeps, n_leds, 3) positions sampled
                evenly over the exposure (motion blur) [mm].
            led_normals_world: (n_leds, 3) unit emission axes, None = isotropic.
            hidden: (n_cams, n_leds) bool, LEDs an opaque object hides from a camera (no
                light reaches it), or None.

        Returns:
            ([(height, width) uint8 (or uint16) per camera], RenderTruth).
        """
        frame_index = _check_frame(frame_index)
        truth, uv_sub = self._truth(self._as_substeps(points_world_mm), led_normals_world,
                                    hidden)
        keys, signal = self._signal_tiles(truth, uv_sub)
        cam_of, ty, tx = self.grid.decode(keys)
        t = self.sensor.object_tile_px
        bank_tile = self.noise.bank_tile_index(frame_index, cam_of, ty, tx)
        z = self.noise.z_tiles.take(bank_tile, axis=0).reshape(-1, t, t)  # (n, t, t)
        values = pixel_values(signal, z, self.sensor)
        bounds = np.searchsorted(cam_of, np.arange(self.n_cams + 1))
        images = []
        for c in range(self.n_cams):
            a, b = bounds[c], bounds[c + 1]
            background = self.noise.background_window(
                c, frame_index, int(self.grid.tiles_y[c]) * t, int(self.grid.tiles_x[c]) * t)
            images.append(self.grid.paste(c, background, ty[a:b], tx[a:b], values[a:b]))
        return images, truth

    # ---------------------------------------------------------- object mode
    def render_object(self, frame_index: int, points_world_mm: np.ndarray,
                      led_normals_world: np.ndarray | None = None,
                      hidden: np.ndarray | None = None
                      ) -> tuple[list[ObjectFrame], RenderTruth]:
        """Object-mode frames of every camera: the grid tiles with a pixel >= threshold.

        Same arguments as `render_grayscale` (hidden included); each tile equals the same
        block of the
        whole frame bit for bit (pixels beyond the sensor edge are 0). With
        `SensorModel.object_guard_ring` the 8 neighbours of every such tile are sent too
        (those no blob touches straight from the precomputed background, no signal).
        """
        frame_index = _check_frame(frame_index)
        truth, uv_sub = self._truth(self._as_substeps(points_world_mm), led_normals_world,
                                    hidden)
        s = self.sensor
        t = s.object_tile_px
        guard = s.object_guard_ring
        # with the guard ring every touched tile may be sent (as a lit tile's neighbour)
        keys, signal = self._signal_tiles(truth, uv_sub, 0.0 if guard else self._signal_min)
        cam_of, ty, tx = self.grid.decode(keys)
        bank_tile = self.noise.bank_tile_index(frame_index, cam_of, ty, tx)
        tiles, lit = object_tile_values(signal, bank_tile, self.noise, s, self._threshold)
        if guard:
            keys, tiles = guard_ring(frame_index, keys, lit, tiles, self.grid, self.noise)
            cam_of, ty, tx = self.grid.decode(keys)
        self.grid.zero_beyond_sensor(tiles, cam_of, ty, tx)
        if not guard:  # (lit before the edge zeroing: beyond the sensor is only noise)
            hit = np.flatnonzero(lit)
            tiles = tiles[hit]
            cam_of, ty, tx = cam_of[hit], ty[hit], tx[hit]
        origins = np.stack([tx * t, ty * t], axis=1).astype(np.int32)
        bounds = np.searchsorted(cam_of, np.arange(self.n_cams + 1))
        frames = []
        for c, cam in enumerate(self.rig.cameras):
            a, b = bounds[c], bounds[c + 1]
            frames.append(ObjectFrame(cam.name, cam.size_px, t, origins[a:b], tiles[a:b],
                                      s.background_dn))
        return frames, truth


def _check_frame(frame_index) -> int:
    if int(frame_index) != frame_index or frame_index < 0:
        raise ConfigError(f"frame_index must be an integer >= 0, found {frame_index!r}")
    return int(frame_index)
