"""Whole frames with real-optics artefacts, and the truth of every bright blob in them.

`ArtefactRenderer(renderer, scene)` draws, for one frame's LED positions, the
`synthetic_data.artefacts.ArtefactScene` into whole frames: the LEDs (the saturated ones
brighter, with their bloom halo), their mirror images, the glints and the hot pixels
through the renderer's tile signal (`TileGrid.signal_tiles`, the same PSF), then per
camera the ambient gradient and the lamp are added, the light is multiplied by the
struts' transmission and the vignetting, and the sensor's response is applied with the
same noise bank as the clean frames (`pixel_values`; a pixel no artefact touches has the
clean frame's value). A frame costs a few whole-image float32 passes per camera.

`render(frame_index, points_world_mm, normals, lit)` -> (images, RenderTruth of the
LEDs (fluxes and peaks of the brightened LEDs included), `BlobTruth`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from synthetic_data.artefacts import ArtefactScene
from synthetic_data.noise_bank import wrapped_window
from synthetic_data.renderer import Renderer, RenderTruth
from synthetic_data.sensor_model import pixel_values

BLOOM_SIGMA_SCALE = 4.0
LAMP_HALO = (0.04, 8.0)  # halo peak fraction, sigma scale


@dataclass(frozen=True, eq=False)
class BlobTruth:
    """What each bright blob of a frame is, beyond the LEDs' own RenderTruth.

    Attributes:
        hidden_fraction: (n_cams, n_leds) fraction of each LED's blob under a strut.
        saturated: (n_leds,) bool, LEDs driven brighter (with a bloom halo).
        others: rows (camera index, kind, LED index or -1, u_px, v_px, peak_dn) of the
            reflections (kind "reflection", the LED mirrored), glints ("glint", the LED
            a near glint circles) and lamps ("lamp") in view.
    """

    hidden_fraction: np.ndarray
    saturated: np.ndarray
    others: list


class ArtefactRenderer:
    """Draws an ArtefactScene into a Renderer's whole frames (see the module docstring)."""

    def __init__(self, renderer: Renderer, scene: ArtefactScene):
        self.renderer = r = renderer
        self.scene = scene
        p = scene.profile
        t = r.sensor.object_tile_px
        # the noise bank row-major, to draw whole frames with the clean frames' noise
        ty, tx = r.noise.tiles_y, r.noise.tiles_x
        self._z = np.ascontiguousarray(r.noise.z_tiles.reshape(ty, tx, t, t).transpose(
            0, 2, 1, 3).reshape(ty * t, tx * t))
        self._light, self._ambient = [], []
        for c, cam in enumerate(r.rig.cameras):
            w, h = (int(v) for v in cam.size_px)
            u = np.arange(w, dtype=np.float32)[None, :]
            v = np.arange(h, dtype=np.float32)[:, None]
            cx, cy = float(cam.matrix[0, 2]), float(cam.matrix[1, 2])
            r2 = (u - cx) ** 2 + (v - cy) ** 2
            corner2 = max(cx, w - cx) ** 2 + max(cy, h - cy) ** 2
            light = (1.0 - p.vignetting * r2 / corner2).astype(np.float32)
            ambient = np.zeros((h, w), np.float32)
            if p.gradient_dn:
                angle = 0.7 + 1.9 * c  # a fixed ramp direction per camera
                ramp = (np.cos(angle) * (u / w - 0.5) + np.sin(angle) * (v / h - 0.5)) + 0.5
                ambient += (p.gradient_dn * np.clip(ramp, 0, 1)).astype(np.float32)
            for lc, lu, lv, ls in scene.lamps:
                if lc == c:
                    ambient += _gaussian(u, v, lu, lv, ls, p.lamp_peak_dn)
                    ambient += _gaussian(u, v, lu, lv, ls * LAMP_HALO[1],
                                         p.lamp_peak_dn * LAMP_HALO[0])
            self._light.append(light)
            self._ambient.append(ambient)

    @classmethod
    def for_scenario(cls, renderer: Renderer, scenario, profile, seed: int) -> ArtefactRenderer:
        """The artefacts of `profile` (an ArtefactProfile) placed from the first frame's LEDs of
        a synthetic_data.motions scenario (artefacts.ArtefactScene)."""
        lit = scenario.active(0)
        points = scenario.positions_mm([0.0])[0]
        truth = renderer.truth(points[lit], scenario.normals_world(0.0, 0))
        n_cams, n = renderer.n_cams, len(scenario.marker_names)
        uv, flux = np.full((n_cams, n, 2), np.nan), np.zeros((n_cams, n))
        uv[:, lit], flux[:, lit] = truth.uv_px, truth.flux_dn
        centres = np.stack([c.center_world_mm for c in renderer.rig.cameras])
        return cls(renderer, ArtefactScene(uv, flux, renderer.sizes_px, points, centres,
                                           profile, seed))

    def render(self, frame_index: int, points_world_mm: np.ndarray,
               normals: np.ndarray | None, lit: np.ndarray):
        """Whole frames of one frame set with the artefacts.

        points_world_mm: (n_substeps, k, 3) the lit LEDs over the exposure [mm];
        normals: (k, 3) or None; lit: (k,) indices of these LEDs in the scene's LEDs.
        Returns ([(h, w) per camera], RenderTruth, BlobTruth).
        """
        r, scene, p = self.renderer, self.scene, self.scene.profile
        pts = r._as_substeps(points_world_mm)
        truth, uv_sub = r._truth(pts, normals)
        saturated = scene.saturated[lit]
        gain = np.where(saturated, p.saturate_gain, 1.0)[None, :]
        truth = replace(truth, flux_dn=truth.flux_dn * gain, peak_dn=truth.peak_dn * gain)
        cam, led = np.nonzero(truth.flux_dn > 0)
        uv = uv_sub.transpose(0, 2, 1, 3)[cam, led]  # (m, n_sub, 2)
        flux, sigma = truth.flux_dn[cam, led], truth.sigma_px[cam, led]
        bloom = saturated[led] & (p.bloom_fraction > 0)
        parts = [r.optics.with_ghosts(cam, uv, flux * np.where(bloom, 1 - p.bloom_fraction, 1),
                                      sigma)]
        parts.append((cam[bloom], uv[bloom], flux[bloom] * p.bloom_fraction,
                      sigma[bloom] * BLOOM_SIGMA_SCALE))
        others = []
        if scene.mirror is not None:
            virtual, axes = scene.mirrored(pts, normals)
            vt, vuv_sub = r._truth(virtual, axes)
            seen = scene.reflection_seen(pts.mean(axis=0)) & (vt.flux_dn > 0)
            vc, vl = np.nonzero(seen)
            vflux = vt.flux_dn[vc, vl] * p.reflectivity * gain[0, vl]
            parts.append((vc, vuv_sub.transpose(0, 2, 1, 3)[vc, vl], vflux, vt.sigma_px[vc, vl]))
            peak = vt.peak_dn[vc, vl] * p.reflectivity * gain[0, vl]
            others += [(int(c), "reflection", int(lit[i]), *vt.uv_px[c, i], float(pk))
                       for c, i, pk in zip(vc, vl, peak, strict=True)]
        if scene.glints:
            n_sub = uv.shape[1] if len(uv) else pts.shape[0]
            pos = scene.glint_positions(frame_index, _by_scene_led(truth.uv_px, lit,
                                                                   len(scene.saturated)))
            gcam = np.array([g.camera for g in scene.glints])
            ok = np.isfinite(pos[:, 0])
            gflux = np.array([g.flux_dn for g in scene.glints])
            gsig = np.array([g.sigma_px for g in scene.glints])
            parts.append((gcam[ok], np.repeat(pos[ok][:, None], n_sub, axis=1), gflux[ok],
                          gsig[ok]))
            for g, (u, v), pk in zip(np.array(scene.glints)[ok], pos[ok],
                                     gflux[ok] / (2 * np.pi * gsig[ok] ** 2), strict=True):
                others.append((g.camera, "glint", g.led, float(u), float(v), float(pk)))
        others += [(c, "lamp", -1, u, v, p.lamp_peak_dn) for c, u, v, _ in scene.lamps]
        blobs = [np.concatenate([q[i] for q in parts]) for i in range(4)]
        keys, signal = r.grid.signal_tiles(*blobs, r.optics)
        cam_of, ty, tx = r.grid.decode(keys)
        bounds = np.searchsorted(cam_of, np.arange(r.n_cams + 1))
        t = r.sensor.object_tile_px
        images = []
        hidden = np.zeros(truth.flux_dn.shape)
        for c in range(r.n_cams):
            a, b = bounds[c], bounds[c + 1]
            light = np.zeros((int(r.grid.tiles_y[c]) * t, int(r.grid.tiles_x[c]) * t),
                             np.float32)
            light = r.grid.paste(c, light, ty[a:b], tx[a:b], signal[a:b])
            light += self._ambient[c]
            light *= self._light[c]
            if scene.has_struts(c):
                h, w = light.shape
                light *= scene.transmission(c, frame_index,
                                            np.arange(w, dtype=np.float32)[None, :],
                                            np.arange(h, dtype=np.float32)[:, None])
                hidden[c] = self._hidden(c, frame_index, truth)
            oy, ox = r.noise.noise_offset(c, frame_index)
            z = wrapped_window(self._z, oy, ox, *light.shape)
            images.append(pixel_values(light, z, r.sensor))
        return images, truth, BlobTruth(hidden, saturated, others)

    def _hidden(self, c: int, frame_index: int, truth: RenderTruth) -> np.ndarray:
        """(n_leds,) fraction of each LED's Gaussian blob in camera c under a strut."""
        out = np.zeros(truth.uv_px.shape[1])
        for i, ((u, v), s) in enumerate(zip(truth.uv_px[c], truth.sigma_px[c], strict=True)):
            if not (np.isfinite(u) and truth.flux_dn[c, i] > 0):
                continue
            rad = int(np.ceil(4 * s))
            uu = np.arange(np.floor(u) - rad, np.floor(u) + rad + 2)[None, :]
            vv = np.arange(np.floor(v) - rad, np.floor(v) + rad + 2)[:, None]
            g = np.exp(-((uu - u) ** 2 + (vv - v) ** 2) / (2 * s * s))
            out[i] = 1.0 - float((g * self.scene.transmission(c, frame_index, uu, vv)).sum()
                                 / g.sum())
        return out


def _gaussian(u, v, cu, cv, sigma, peak):
    """(h, w) float32 peak exp(-d^2 / (2 sigma^2)) around (cu, cv) [px]."""
    gu = np.exp(-((u - cu) ** 2) / (2 * sigma * sigma))
    gv = np.exp(-((v - cv) ** 2) / (2 * sigma * sigma))
    return (peak * gv * gu).astype(np.float32)


def _by_scene_led(uv_px: np.ndarray, lit: np.ndarray, n_leds: int) -> np.ndarray:
    """(n_cams, n_leds, 2) the lit LEDs' uv at their scene index, NaN for the unlit."""
    out = np.full((uv_px.shape[0], n_leds, 2), np.nan)
    out[:, lit] = uv_px
    return out
