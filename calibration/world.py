"""Place a calibrated rig in the frame the user defines.

- Ground square (an L-frame of three markers): origin at marker 0, x towards
  marker 1, y in the square's plane towards marker 2, z = x cross y. Its known
  arm lengths can also fix the scale of a scale-free (single-LED) calibration.
- Wing-box triad from `scene.toml`: the world becomes F_B, by a rigid fit of the
  measured body-frame markers to their nominal `body_mm`.

Transforms are X_new = scale * R_new_from_old @ X_old + t_new [mm].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.model import RigState
from calibration.sighting_points import triangulate_sightings
from calibration.sightings import Sightings
from irtrack.body.geometry import rigid_fit
from irtrack.records.errors import CalibrationError
from irtrack.records.markers import MarkerLayout


@dataclass(frozen=True)
class WorldTransform:
    """X_new = scale * R_new_from_old @ X_old + t_new; `name` says which frame."""

    R_new_from_old: np.ndarray
    t_new: np.ndarray
    scale: float = 1.0
    name: str = "world"

    def apply(self, state: RigState) -> RigState:
        return state.transformed(self.R_new_from_old, self.t_new, self.scale)


def triangulate_markers(state: RigState, sightings: Sightings) -> np.ndarray:
    """(n_points, 3) marker positions: median over frames of each triangulated point.

    Raises CalibrationError naming the markers that fewer than 2 cameras saw.
    """
    C, F, m = sightings.uv_px.shape[:3]
    points = triangulate_sightings(state, sightings.uv_px.reshape(C, F * m, 2)).reshape(F, m, 3)
    with np.errstate(all="ignore"):
        out = np.nanmedian(points, axis=0) if np.isfinite(points).any() else points[0]
    missing = [str(i) for i in range(m) if not np.all(np.isfinite(out[i]))]
    if missing:
        raise CalibrationError(
            f"world-frame marker(s) {', '.join(missing)} seen by fewer than 2 cameras in every"
            " frame; record the ground square (or triad) where >= 2 cameras see each marker"
        )
    return out


def ground_square_transform(markers_mm: np.ndarray, arms_mm: tuple[float, float] | None = None,
                            fix_scale: bool = False) -> WorldTransform:
    """World frame of a ground square from its (3, 3) markers: origin, +x, +y.

    With `fix_scale` the scene is scaled so the mean of the two arm lengths
    matches `arms_mm` (for scale-free calibrations).
    """
    p = np.asarray(markers_mm, dtype=np.float64).reshape(3, 3)
    x = p[1] - p[0]
    y = p[2] - p[0]
    z = np.cross(x, y)
    if np.linalg.norm(z) < 1e-6 * np.linalg.norm(x) * np.linalg.norm(y):
        raise CalibrationError(
            f"ground-square markers {p.round(1).tolist()} are collinear; put marker 1 on the"
            " x arm and marker 2 on the y arm of the square"
        )
    x /= np.linalg.norm(x)
    z /= np.linalg.norm(z)
    R = np.vstack([x, np.cross(z, x), z])  # rows: world axes in the old frame
    scale = 1.0
    if fix_scale:
        if arms_mm is None:
            raise CalibrationError("fixing the scale from the ground square needs its arm lengths")
        measured = 0.5 * (np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[2] - p[0]))
        scale = 0.5 * (arms_mm[0] + arms_mm[1]) / measured
    return WorldTransform(R, -scale * R @ p[0], scale, "ground square")


def triad_transform(layout: MarkerLayout, markers: np.ndarray) -> WorldTransform:
    """World = F_B from the measured body-frame markers (n, 3), ordered as
    `layout.body_frame_markers`."""
    nominal = layout.body_mm[list(layout.body_frame_indices)]
    measured = np.asarray(markers, dtype=np.float64)
    if measured.shape != nominal.shape:
        raise CalibrationError(
            f"triad: expected {len(nominal)} markers ({', '.join(layout.body_frame_markers)})"
            f" but found {len(measured)}"
        )
    R, t = rigid_fit(measured, nominal)
    return WorldTransform(R, t, 1.0, f"body frame of {layout.name}")
