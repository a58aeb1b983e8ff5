"""What real IR optics add to a frame: the `--optics` profiles of irtrack-synth.

`ArtefactProfile` holds one switch per artefact (0 = off); `PROFILES` names three:
- "clean": none (the renderer's frames, bit for bit);
- "lab": a tidy lab: one thin strut in one camera, a faint mirror, two glints per camera
  (one near an LED), 5 % of the LEDs saturated, mild gradient and vignetting, 10 hot
  pixels per megapixel, no lamp;
- "harsh": struts in three cameras, a bright mirror, six glints per camera (half within
  10-25 px of an LED), 15 % of the LEDs saturated and blooming, a strong gradient and
  vignetting, 30 hot pixels per megapixel (some saturated), a lamp in one camera.
`profile(name, overrides)` gives a profile with some switches changed (e.g. glints=0).

`ArtefactScene(renderer, profile, seed, points_mm)` places them once per dataset from
the first frame's LED positions points_mm (n_leds, 3) [mm] (a pure function of the
seed): struts through the wing's image, a plane mirror beside the wing, glint tracks,
the lamp away from the LEDs, the saturated LEDs. `synthetic_data.artefact_frames` draws
them into each frame and reports what each bright blob is.

Artefacts, per camera, in image space unless said:
- occluders: straight struts (a cable, a strut, a wing edge) `strut_width_px` wide that
  sway `strut_sway_px` (sinusoid over frames), opaque with a 1 px soft edge; an LED
  under one loses that fraction of its blob (truth: hidden_fraction);
- reflections: a plane mirror in the world (reflectivity r, a disc of mirror_radius_mm);
  each LED's virtual image (mirrored position and axis) is drawn where a camera sees it
  in the disc, so reflections are consistent 3-D points across views;
- glints: small specular spots (sigma 0.6-1.3 px) moving 1-6 px a frame; the "near" ones
  circle an LED at 10-25 px;
- saturation: some LEDs `saturate_gain` x brighter (clipped at the sensor's maximum) with
  a bloom halo (`bloom_fraction` of the flux at 4 x the sigma, centred on the LED);
- gradient (linear ambient ramp up to gradient_dn), vignetting (light falls as
  1 - vignetting (r / r_corner)^2; hot pixels lit by it too), hot pixels (the sensor's
  own, more of them), a lamp (a saturated Gaussian disc with a wide halo).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from irtrack.records.errors import ConfigError

ARTEFACTS = ("occluders", "reflections", "glints", "saturation", "gradient", "vignetting",
             "hot_pixels", "lamp")


@dataclass(frozen=True)
class ArtefactProfile:
    """One switch per artefact (0 = off).

    Attributes:
        occluded_cameras: how many cameras have struts in view.
        struts_per_camera: struts in each of those cameras.
        strut_width_px: (low, high) strut width, uniform [px].
        strut_sway_px: strut sway amplitude [px] (a period of 40-120 frames).
        reflectivity: mirror reflectivity (0 = no mirror).
        mirror_radius_mm: radius of the mirror disc [mm].
        glints: glints per camera.
        glint_near_fraction: fraction of the glints circling an LED at 10-25 px.
        glint_flux: (low, high) glint flux as a fraction of the median LED flux.
        saturate_fraction: fraction of the LEDs driven brighter.
        saturate_gain: flux factor of those LEDs.
        bloom_fraction: flux fraction of their halo.
        gradient_dn: ambient ramp across the image, 0 to this [DN].
        vignetting: relative light loss in the image corners.
        hot_pixels_per_megapixel: hot pixels (replaces the sensor's; 0 keeps it).
        hot_pixel_max_dn: brightest hot pixel [DN] (0 keeps the sensor's range).
        lamps: cameras with a lamp in view.
        lamp_peak_dn: the lamp's peak before clipping [DN].
    """

    occluded_cameras: int = 0
    struts_per_camera: int = 0
    strut_width_px: tuple[float, float] = (2.0, 5.0)
    strut_sway_px: float = 0.0
    reflectivity: float = 0.0
    mirror_radius_mm: float = 700.0
    glints: int = 0
    glint_near_fraction: float = 0.5
    glint_flux: tuple[float, float] = (0.3, 1.2)
    saturate_fraction: float = 0.0
    saturate_gain: float = 1.0
    bloom_fraction: float = 0.0
    gradient_dn: float = 0.0
    vignetting: float = 0.0
    hot_pixels_per_megapixel: float = 0.0
    hot_pixel_max_dn: float = 0.0
    lamps: int = 0
    lamp_peak_dn: float = 600.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            if any(not np.isfinite(v) or v < 0 for v in values):
                raise ConfigError(f"optics {f.name}={value!r}: must be >= 0")
        for name in ("reflectivity", "glint_near_fraction", "saturate_fraction",
                     "bloom_fraction", "vignetting"):
            if getattr(self, name) > 1:
                raise ConfigError(f"optics {name}={getattr(self, name)!r}: a fraction, 0 to 1")
        if self.saturate_fraction and self.saturate_gain < 1:
            raise ConfigError("optics saturate_gain: >= 1 (a saturated LED is brighter)")

    @property
    def clean(self) -> bool:
        """No artefact is on (the renderer's frames unchanged)."""
        return not any(getattr(self, f) for fs in _SWITCHES.values() for f in fs)

    def to_dict(self) -> dict:
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
                for f in fields(self)}


PROFILES = {
    "clean": ArtefactProfile(),
    "lab": ArtefactProfile(
        occluded_cameras=1, struts_per_camera=1, strut_width_px=(2.0, 4.0), strut_sway_px=2.0,
        reflectivity=0.15, glints=2, glint_near_fraction=0.5, glint_flux=(0.2, 0.6),
        saturate_fraction=0.05, saturate_gain=2.5, bloom_fraction=0.03, gradient_dn=6.0,
        vignetting=0.2, hot_pixels_per_megapixel=10.0),
    "harsh": ArtefactProfile(
        occluded_cameras=3, struts_per_camera=2, strut_width_px=(2.0, 6.0), strut_sway_px=4.0,
        reflectivity=0.45, glints=6, glint_near_fraction=0.5, glint_flux=(0.3, 1.2),
        saturate_fraction=0.15, saturate_gain=6.0, bloom_fraction=0.06, gradient_dn=18.0,
        vignetting=0.4, hot_pixels_per_megapixel=30.0, hot_pixel_max_dn=300.0, lamps=1),
}

# which switches each artefact name of `profile(..., off=...)` sets to 0
_SWITCHES = {"occluders": ("occluded_cameras",), "reflections": ("reflectivity",),
             "glints": ("glints",), "saturation": ("saturate_fraction",),
             "gradient": ("gradient_dn",), "vignetting": ("vignetting",),
             "hot_pixels": ("hot_pixels_per_megapixel", "hot_pixel_max_dn"),
             "lamp": ("lamps",)}


def profile(name: str, overrides: dict | None = None, off: tuple[str, ...] = ()
            ) -> ArtefactProfile:
    """The named profile (PROFILES) with some fields changed (overrides: field -> value)
    and some artefacts (ARTEFACTS names) switched off. ConfigError names a bad key."""
    if name not in PROFILES:
        raise ConfigError(f"--optics {name!r} is unknown; choose one of {', '.join(PROFILES)}")
    base = PROFILES[name]
    changes = {}
    for key in off:
        if key not in _SWITCHES:
            raise ConfigError(f"--optics-off {key!r} is not an artefact; choose from"
                              f" {', '.join(ARTEFACTS)}")
        changes.update(dict.fromkeys(_SWITCHES[key], 0))
    known = {f.name: f for f in fields(ArtefactProfile)}
    for key, value in (overrides or {}).items():
        if key not in known:
            raise ConfigError(f"--optics-set {key}: unknown; known: {', '.join(known)}")
        old = getattr(base, key)
        try:
            if isinstance(old, tuple):
                new = tuple(float(v) for v in str(value).split(":"))
                if len(new) != 2:
                    raise ValueError
            else:
                new = type(old)(float(value)) if isinstance(old, int) else float(value)
        except ValueError:
            form = "LOW:HIGH" if isinstance(old, tuple) else "a number"
            raise ConfigError(f"--optics-set {key}={value}: expected {form}") from None
        changes[key] = new
    return replace(base, **changes)


@dataclass(frozen=True, eq=False)
class Strut:
    """A straight opaque strut in one camera's image: points p with
    |n . p - offset| < width / 2 (+ sway sin(2 pi frame / period + phase))."""

    camera: int
    normal: np.ndarray  # (2,) unit normal of the line in (u, v)
    offset_px: float
    width_px: float
    sway_px: float
    period_frames: float
    phase: float

    def offset_at(self, frame: int) -> float:
        return self.offset_px + self.sway_px * np.sin(2 * np.pi * frame / self.period_frames
                                                      + self.phase)


@dataclass(frozen=True, eq=False)
class Glint:
    """A moving specular spot in one camera: near an LED (circling it at radius_px,
    angular rate [rad/frame]) or free (start uv + velocity [px/frame], wrapped)."""

    camera: int
    led: int  # -1 = free
    start_px: np.ndarray  # (2,) free: start position; near: (radius, start angle)
    velocity: np.ndarray  # (2,) free: px per frame; near: (angular rate, 0)
    flux_dn: float
    sigma_px: float


class ArtefactScene:
    """The artefacts of one dataset, placed from the seed and the first frame.

    Args:
        uv_px: (n_cams, n_leds, 2) the LEDs' image positions in the first frame [px].
        flux_dn: (n_cams, n_leds) their fluxes [DN].
        sizes_px: (n_cams, 2) sensor (width, height) [px].
        points_mm: (n_leds, 3) the LEDs' world positions in the first frame [mm].
        camera_centres_mm: (n_cams, 3) [mm].
        profile: ArtefactProfile; seed: integer >= 0.

    Attributes:
        struts, glints: lists of Strut / Glint; saturated: (n_leds,) bool;
        mirror: (point (3,), unit normal (3,)) [mm] or None; lamps: list of (camera,
        u, v, sigma_px).
    """

    def __init__(self, uv_px, flux_dn, sizes_px, points_mm, camera_centres_mm,
                 profile: ArtefactProfile, seed: int):
        self.profile = p = profile
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x0B71C5]))
        n_cams, n_leds = uv_px.shape[:2]
        self.sizes_px = np.asarray(sizes_px)
        seen = np.isfinite(uv_px[..., 0]) & (flux_dn > 0)
        self.struts = []
        for c in rng.permutation(n_cams)[: min(p.occluded_cameras, n_cams)]:
            for _ in range(p.struts_per_camera):
                leds = np.flatnonzero(seen[c])
                if not len(leds):
                    continue
                through = uv_px[c, rng.choice(leds)]
                angle = rng.uniform(0, np.pi)
                normal = np.array([np.cos(angle), np.sin(angle)])
                width = rng.uniform(*p.strut_width_px)
                # through an LED, off it by up to a blob width: the LED is partly hidden
                shift = rng.uniform(-1, 1) * (0.5 * width + 3.0)
                self.struts.append(Strut(int(c), normal, float(normal @ through + shift), width,
                                         p.strut_sway_px, rng.uniform(40, 120),
                                         rng.uniform(0, 2 * np.pi)))
        self.saturated = rng.random(n_leds) < p.saturate_fraction
        self.mirror = None
        if p.reflectivity > 0:
            # a glossy wall beside the wing, facing it along y (the wing's span)
            normal = np.array([0.0, -1.0, 0.0])
            point = np.array([points_mm[:, 0].mean(), points_mm[:, 1].max() + 60.0,
                              points_mm[:, 2].mean()])
            self.mirror = (point, normal)
        self.camera_centres_mm = np.asarray(camera_centres_mm)
        median_flux = float(np.median(flux_dn[seen])) if seen.any() else 1000.0
        self.glints = []
        for c in range(n_cams):
            w, h = self.sizes_px[c]
            for g in range(p.glints):
                flux = median_flux * rng.uniform(*p.glint_flux)
                sigma = rng.uniform(0.6, 1.3)
                leds = np.flatnonzero(seen[c])
                if g < round(p.glints * p.glint_near_fraction) and len(leds):
                    self.glints.append(Glint(c, int(rng.choice(leds)), np.array(
                        [rng.uniform(10, 25), rng.uniform(0, 2 * np.pi)]), np.array(
                        [rng.uniform(-0.05, 0.05), 0.0]), flux, sigma))
                else:
                    speed, heading = rng.uniform(1, 6), rng.uniform(0, 2 * np.pi)
                    self.glints.append(Glint(c, -1, np.array([rng.uniform(0, w),
                                                              rng.uniform(0, h)]),
                                             speed * np.array([np.cos(heading),
                                                               np.sin(heading)]), flux, sigma))
        self.lamps = []
        for c in rng.permutation(n_cams)[: min(p.lamps, n_cams)]:
            w, h = self.sizes_px[c]
            for _ in range(200):  # away from every LED of that camera
                u, v = rng.uniform(0.1, 0.9) * w, rng.uniform(0.1, 0.9) * h
                d = np.hypot(uv_px[c, :, 0] - u, uv_px[c, :, 1] - v)
                if not np.any(d[np.isfinite(d)] < 250):
                    self.lamps.append((int(c), u, v, rng.uniform(6, 12)))
                    break

    def glint_positions(self, frame: int, led_uv_px: np.ndarray) -> np.ndarray:
        """(n_glints, 2) glint centres in `frame` [px] (NaN: its LED not in view);
        led_uv_px (n_cams, n_leds, 2) the LEDs' positions this frame."""
        out = np.empty((len(self.glints), 2))
        for i, g in enumerate(self.glints):
            if g.led >= 0:
                radius, angle0 = g.start_px
                angle = angle0 + g.velocity[0] * frame
                out[i] = led_uv_px[g.camera, g.led] + radius * np.array([np.cos(angle),
                                                                        np.sin(angle)])
            else:
                out[i] = np.mod(g.start_px + g.velocity * frame, self.sizes_px[g.camera])
        return out

    def mirrored(self, points_mm: np.ndarray, normals: np.ndarray | None):
        """The LEDs' virtual images in the mirror: (points (..., 3) [mm], axes or None)."""
        point, n = self.mirror
        d = (points_mm - point) @ n
        virtual = points_mm - 2.0 * d[..., None] * n
        axes = None if normals is None else normals - 2.0 * (normals @ n)[..., None] * n
        return virtual, axes

    def reflection_seen(self, points_mm: np.ndarray) -> np.ndarray:
        """(n_cams, n_leds) bool: each camera sees the LED (points_mm (n_leds, 3), on the
        mirror's front side, as the cameras) reflected inside the mirror disc."""
        point, n = self.mirror
        virtual, _ = self.mirrored(points_mm, None)
        c = self.camera_centres_mm[:, None, :]
        front_c = (c - point) @ n > 0  # (n_cams, 1)
        front_p = (points_mm - point) @ n > 0  # (n_leds,)
        ray = virtual[None] - c  # camera -> virtual LED
        denom = ray @ n
        s = ((point - c) @ n) / np.where(np.abs(denom) > 1e-12, denom, np.nan)
        hit = c + s[..., None] * ray
        inside = np.linalg.norm(hit - point, axis=-1) <= self.profile.mirror_radius_mm
        return front_c & front_p[None] & (s > 0) & (s < 1) & inside

    def transmission(self, camera: int, frame: int, u: np.ndarray, v: np.ndarray):
        """Strut transmission 0..1 at pixel centres (u, v) (broadcastable) of a camera."""
        out = np.ones(np.broadcast(u, v).shape, np.float32)
        for s in self.struts:
            if s.camera != camera:
                continue
            dist = np.abs(s.normal[0] * u + s.normal[1] * v - s.offset_at(frame))
            out *= np.clip(dist - 0.5 * s.width_px + 0.5, 0.0, 1.0).astype(np.float32)
        return out

    def has_struts(self, camera: int) -> bool:
        return any(s.camera == camera for s in self.struts)
