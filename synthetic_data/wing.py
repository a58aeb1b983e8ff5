"""The SmartX-Alpha-like wing: 27 IR LEDs on its bottom surface, their positions
for given trailing-edge displacements and wing pose.

Geometry (Sun et al. 2022, Sec. III; dimensions chosen to be credible):
- span 1500 mm, chord 400 mm, six TRIC trailing-edge modules of 250 mm each;
- the rigid wing box carries 3 LEDs that define F_B (their pairwise distances
  differ, 533.8 / 908.0 / 1420.0 mm, so the triad labels itself);
- each module has two span stations (at 1/4 and 3/4 of its span), each with
  one LED on the fixed part (x = 260 mm) and one on the morphing trailing edge
  (x = 395 mm): 24 LEDs;
- all LEDs sit on the bottom surface and emit downwards (-z_B) into a cone;
- a built wing has its LEDs glued within a placement error of that nominal
  layout (`glued_layout`, seeded): the renderer draws the glued LEDs, the
  tracker knows only the nominal layout.

F_B: x chordwise towards the trailing edge, y spanwise root -> tip, z up; origin
at the root leading edge. The world frame F_C of the rig has z up, the wing
about 2 m above the cameras.

A trailing-edge LED moves on an arc of radius `morph_length_mm` about the
start of the morphing section: a displacement z gives dz = z and
dx = -(L - sqrt(L^2 - z^2)).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from irtrack.body.geometry import euler_from_rotation, rotation_from_euler
from irtrack.records.errors import ConfigError
from irtrack.records.markers import MarkerLayout

SPAN_MM = 1500.0
CHORD_MM = 400.0
N_MODULES = 6
MODULE_SPAN_MM = SPAN_MM / N_MODULES
N_STATIONS = 2 * N_MODULES
FIXED_X_MM = 260.0
TRAILING_EDGE_X_MM = 395.0
MORPH_START_X_MM = 260.0
BOX_Z_MM = -25.0  # bottom skin under the wing box
FIXED_Z_MM = -18.0
TRAILING_EDGE_Z_MM = -4.0
GLUE_STREAM = 0x61_75_65  # seed stream of the placement errors
PLACEMENT_ERROR_MM = 0.3  # RMS 3-D distance of a glued LED from its nominal place
BOX_MARKERS_MM = {
    "box_root": (80.0, 40.0, BOX_Z_MM),
    "box_tip": (80.0, 1460.0, BOX_Z_MM),
    "box_mid": (200.0, 560.0, BOX_Z_MM),
}


def station_span_mm() -> np.ndarray:
    """(12,) spanwise y of the stations [mm], station 1 at the root."""
    k = np.arange(N_STATIONS)
    return MODULE_SPAN_MM * (k // 2) + MODULE_SPAN_MM * (0.25 + 0.5 * (k % 2))


def default_layout() -> MarkerLayout:
    """The 27-LED marker layout in F_B (what `scene.toml` holds)."""
    names, body, roles, stations, modules = [], [], [], [], []
    for name, p in BOX_MARKERS_MM.items():
        names.append(name)
        body.append(p)
        roles.append("body")
        stations.append(0)
        modules.append(0)
    for i, y in enumerate(station_span_mm(), start=1):
        module = (i + 1) // 2
        for role, x, z in (("fixed", FIXED_X_MM, FIXED_Z_MM),
                           ("trailing_edge", TRAILING_EDGE_X_MM, TRAILING_EDGE_Z_MM)):
            names.append(f"{'fx' if role == 'fixed' else 'te'}{i:02d}")
            body.append((x, y, z))
            roles.append(role)
            stations.append(i)
            modules.append(module)
    return MarkerLayout(
        names=names, body_mm=body, roles=roles, stations=stations, modules=modules,
        body_frame_markers=tuple(BOX_MARKERS_MM), name="SmartX-Alpha-like wing",
    )


def glued_layout(layout: MarkerLayout, seed: int,
                 placement_error_mm: float = PLACEMENT_ERROR_MM) -> MarkerLayout:
    """The layout as built: each LED displaced from its nominal F_B place by an isotropic
    Gaussian error whose 3-D RMS is `placement_error_mm` [mm] (sigma / sqrt(3) per axis).

    A pure function of `seed` (its own stream, apart from the renderer's noise); 0 mm gives
    the nominal layout back.
    """
    if not placement_error_mm >= 0:
        raise ConfigError(f"placement_error_mm must be >= 0, found {placement_error_mm!r}")
    rng = np.random.default_rng([int(seed), GLUE_STREAM])
    error = rng.normal(0.0, placement_error_mm / np.sqrt(3.0), layout.body_mm.shape)
    return replace(layout, body_mm=layout.body_mm + error,
                   name=f"{layout.name}, LEDs glued ({placement_error_mm:g} mm RMS, seed {seed})")


def marker_positions_body(layout: MarkerLayout, z_mm: np.ndarray) -> np.ndarray:
    """Trailing-edge displacements z_mm (..., n_stations) [mm] -> (..., n_markers, 3) in F_B."""
    z_mm = np.asarray(z_mm, dtype=np.float64)
    te = layout.trailing_edge_indices
    if z_mm.shape[-1] != len(te):
        raise ValueError(f"z_mm: expected (..., {len(te)}) displacements, found {z_mm.shape}")
    out = np.broadcast_to(layout.body_mm, z_mm.shape[:-1] + layout.body_mm.shape).copy()
    arm = layout.body_mm[te, 0] - MORPH_START_X_MM
    out[..., te, 2] += z_mm
    out[..., te, 0] -= arm - np.sqrt(np.maximum(arm**2 - z_mm**2, 0.0))
    return out


@dataclass(frozen=True, eq=False)
class WingPose:
    """Pose of F_B in the world: p_world = R_world_from_body @ p_body + r_BC_mm."""

    R_world_from_body: np.ndarray
    r_BC_mm: np.ndarray

    @staticmethod
    def from_euler(theta_rad: float, phi_rad: float, psi_rad: float, r_BC_mm) -> WingPose:
        return WingPose(rotation_from_euler(theta_rad, phi_rad, psi_rad),
                        np.asarray(r_BC_mm, dtype=np.float64))

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        """(theta, phi, psi) pitch, roll, yaw [rad] (irtrack.body.geometry convention)."""
        return euler_from_rotation(self.R_world_from_body)

    def to_world(self, points_body_mm: np.ndarray) -> np.ndarray:
        """(..., 3) F_B points -> (..., 3) world points [mm]."""
        return points_body_mm @ self.R_world_from_body.T + self.r_BC_mm


# The wing in the rig: mid-span over the rig's origin, slightly pitched and yawed
# so F_B differs from the world frame in every axis.
BASELINE_POSE = WingPose.from_euler(
    np.deg2rad(2.0), np.deg2rad(-1.0), np.deg2rad(1.5), (-200.0, -750.0, 0.0)
)


@dataclass(frozen=True)
class WingMotion:
    """Rigid motion of the wing in the world, a pure function of time.

    Pitch oscillation about the baseline and a heave (vertical) vibration, as
    wind-tunnel flow and the test stand would cause. Zero amplitudes = static.
    """

    pitch_amplitude_deg: float = 0.0
    pitch_frequency_hz: float = 1.0
    heave_amplitude_mm: float = 0.0
    heave_frequency_hz: float = 12.0

    def pose_at(self, t_s: float, baseline: WingPose = BASELINE_POSE) -> WingPose:
        pitch = np.deg2rad(self.pitch_amplitude_deg) * np.sin(
            2 * np.pi * self.pitch_frequency_hz * t_s)
        heave = self.heave_amplitude_mm * np.sin(2 * np.pi * self.heave_frequency_hz * t_s)
        theta, phi, psi = baseline.euler_rad
        return WingPose.from_euler(theta + pitch, phi, psi,
                                   baseline.r_BC_mm + np.array([0.0, 0.0, heave]))


def marker_positions_world(
    layout: MarkerLayout, z_mm: np.ndarray, pose: WingPose = BASELINE_POSE
) -> np.ndarray:
    """Displacements (..., n_stations) [mm] and a pose -> (..., n_markers, 3) world [mm]."""
    return pose.to_world(marker_positions_body(layout, z_mm))


def led_normals_world(layout: MarkerLayout, pose: WingPose = BASELINE_POSE) -> np.ndarray:
    """(n_markers, 3) unit emission axes in the world: -z_B (down, towards the cameras)."""
    return np.broadcast_to(-pose.R_world_from_body[:, 2], (len(layout), 3)).copy()
