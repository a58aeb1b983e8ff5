"""Body frame F_B from the wing-box markers, Euler angles and the wing shape z1..z12.

Sun et al. 2022, Sec. III: F_C -> F_B is a translation r_BC then rotations in
pitch, roll, yaw (theta, phi, psi), updated continuously from the three wing-box
markers; z_i is the trailing-edge displacement relative to the baseline
(unmorphed) shape. Convention (irtrack.body.geometry):

    p_world = R_world_from_body @ p_body + r_BC,
    R_world_from_body = R_y(theta) R_x(phi) R_z(psi).

F_B is the least-squares rigid fit (Kabsch) of the F_B markers' nominal body
coordinates to their measured world (F_C) positions. The wing is a marker set
(irtrack.records.marker_set, `wing_marker_set`): the markers F_B is fitted to are its
rigid part, the morphing LEDs move with it and are expressed in F_B.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from irtrack.body.geometry import euler_from_rotation, kabsch
from irtrack.records.errors import SceneError, ShapeError
from irtrack.records.marker_set import MarkerSet
from irtrack.records.markers import MarkerLayout


@dataclass(frozen=True, eq=False)
class BodyFrame:
    """Pose of F_B in the world.

    Attributes:
        R_world_from_body: (3, 3).
        r_BC_mm: (3,) origin of F_B in the world [mm].
        euler_rad: (theta, phi, psi) pitch, roll, yaw [rad].
        fit_rms_mm: RMS residual of the rigid fit over the F_B markers [mm].
    """

    R_world_from_body: np.ndarray
    r_BC_mm: np.ndarray
    euler_rad: tuple[float, float, float]
    fit_rms_mm: float

    def to_body(self, points_world_mm: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) F_B [mm]: R^T (p - r_BC)."""
        return (points_world_mm - self.r_BC_mm) @ self.R_world_from_body

    def to_world(self, points_body_mm: np.ndarray) -> np.ndarray:
        """(..., 3) F_B points -> (..., 3) world [mm]."""
        return points_body_mm @ self.R_world_from_body.T + self.r_BC_mm

    @property
    def euler_deg(self) -> tuple[float, float, float]:
        return tuple(float(np.rad2deg(a)) for a in self.euler_rad)


def check_body_frame_markers(layout: MarkerLayout) -> None:
    """Raise SceneError unless the layout names >= 3 F_B markers (the wing-box triad)."""
    names = list(getattr(layout, "body_frame_markers", ()) or ())
    missing = [n for n in names if n not in layout.names]
    if len(names) < 3 or missing:
        raise SceneError(
            f"scene '{layout.name}': need the three wing-box markers that define F_B in"
            f" [scene] body_frame_markers, found {names}"
            + (f" (not in [[markers]]: {missing})" if missing else "")
        )


FIT_MARKERS = ("triad", "rigid")


def fit_indices(layout: MarkerLayout, fit: str = "triad") -> np.ndarray:
    """Markers whose nominal F_B coordinates the rigid fit uses.

    "triad": the layout's body_frame_markers (the paper's definition).
    "rigid": those plus every marker with role "fixed" (rigid with the wing box:
    the fixed part of each module). More points and a longer chordwise lever arm
    (80 -> 260 mm instead of 80 -> 200 mm on the default wing) cut the pitch
    error of F_B, which the trailing-edge z_i inherit times their distance
    from the box.
    """
    if fit not in FIT_MARKERS:
        raise SceneError(f"body-frame fit must be one of {FIT_MARKERS}, found {fit!r}")
    idx = list(layout.body_frame_indices)
    if fit == "rigid":
        idx += [i for i, r in enumerate(layout.roles) if r == "fixed" and i not in idx]
    return np.array(idx, dtype=np.int64)


def wing_marker_set(layout: MarkerLayout, fit: str = "triad") -> MarkerSet:
    """The wing as a marker set: the markers of `fit_indices(layout, fit)` rigid (the wing
    box, F_B), the others moving; pivot at F_B's origin."""
    return MarkerSet.from_layout(layout, fit_indices(layout, fit))


def fit_body_frame(points_world_mm: np.ndarray, layout: MarkerLayout,
                   indices: np.ndarray | None = None,
                   reference_body_mm: np.ndarray | None = None) -> BodyFrame | None:
    """F_B from measured marker positions (n_markers, 3) [mm], NaN where missing.

    Kabsch fit of the reference F_B coordinates (default nominal) of `indices`
    (default the F_B triad) to their measured positions; returns None when the markers
    measured do not pin the pose (the pose is then unknown for this frame): any of the
    triad missing, unless `indices` holds more markers (the rigid fit) of which at
    least three not on one line (spread >= 1 mm) are measured, e.g. a dead wing-box LED.
    """
    points_world_mm = np.asarray(points_world_mm, dtype=np.float64)
    if points_world_mm.shape != (len(layout), 3):
        raise ShapeError(f"points_world_mm: expected shape ({len(layout)}, 3) but found"
                         f" {points_world_mm.shape}")
    idx = layout.body_frame_indices if indices is None else indices
    measured = points_world_mm[idx]
    ref = layout.body_mm if reference_body_mm is None else reference_body_mm
    ok = ~np.isnan(measured[:, 0])
    nominal, measured = ref[idx][ok], measured[ok]
    if not np.isfinite(points_world_mm[layout.body_frame_indices]).all() and (
            len(idx) <= 3 or len(nominal) < 3
            or np.linalg.svd(nominal - nominal.mean(axis=0), compute_uv=False)[1] < 1.0):
        return None
    R, t = kabsch(nominal, measured)
    resid = nominal @ R.T + t - measured
    rms = float(np.sqrt(np.mean(np.sum(resid**2, axis=1))))
    return BodyFrame(R, t, euler_from_rotation(R), rms)


@dataclass(frozen=True, eq=False)
class WingShape:
    """The wing shape of one frame set.

    Attributes:
        z_mm: (n_stations,) trailing-edge displacement z1..z12 vs the baseline [mm]; NaN
            where the station's trailing-edge marker or F_B is missing.
        points_body_mm: (n_markers, 3) every marker in F_B [mm], NaN where missing.
        frame: the body frame, or None when it could not be fitted.
    """

    z_mm: np.ndarray
    points_body_mm: np.ndarray
    frame: BodyFrame | None

    @property
    def euler_deg(self) -> tuple[float, float, float]:
        return self.frame.euler_deg if self.frame else (np.nan, np.nan, np.nan)


class Baseline:
    """Reference (unmorphed) F_B shape that z_i is measured against.

    Default: the nominal shape of the scene (`layout.body_mm`, the reference of
    `truth_wing.csv`). `capture` replaces it by the mean F_B positions over frames
    the user marks as unmorphed. F_B itself is always fitted to the nominal
    coordinates of the fit markers (`fit_indices`), so F_B is the scene's frame; when
    some fit markers are missing, the others are fitted to their baseline positions
    (the full fit's frame), so that losing one (a dead LED) does not shift F_B by the
    LEDs' placement errors.
    """

    def __init__(self, layout: MarkerLayout, body_mm: np.ndarray | None = None,
                 fit: str = "triad"):
        check_body_frame_markers(layout)
        self.layout = layout
        self.fit = fit
        self.marker_set = wing_marker_set(layout, fit)
        self._fit_idx = self.marker_set.rigid_indices
        self.body_mm = np.array(layout.body_mm if body_mm is None else body_mm, dtype=np.float64)
        if self.body_mm.shape != (len(layout), 3):
            raise ShapeError(f"baseline body_mm: expected ({len(layout)}, 3), found"
                             f" {self.body_mm.shape}")
        self._te = np.asarray(layout.trailing_edge_indices, dtype=np.int64)
        self._ref_z = self.body_mm[self._te, 2].copy()
        # F_B is fitted to the set's rigid markers (module docstring): their centred form
        nominal = self.marker_set.body_mm[self._fit_idx]
        self._ca = nominal.mean(axis=0)
        self._A0 = nominal - self._ca
        self._A0T = self._A0.T.copy()
        self._inv_n = 1.0 / len(nominal)

    @staticmethod
    def capture(layout: MarkerLayout, points_body_mm: np.ndarray, fit: str = "triad") -> Baseline:
        """Mean of (n_frames, n_markers, 3) F_B positions of unmorphed frames; markers
        never seen keep their nominal position."""
        points_body_mm = np.asarray(points_body_mm, dtype=np.float64)
        if points_body_mm.ndim != 3 or points_body_mm.shape[1:] != (len(layout), 3):
            raise ShapeError(f"baseline frames: expected (n_frames, {len(layout)}, 3), found"
                             f" {points_body_mm.shape}")
        n = np.sum(np.isfinite(points_body_mm), axis=0)
        with np.errstate(invalid="ignore"):
            mean = np.nansum(points_body_mm, axis=0) / n
        return Baseline(layout, np.where(n > 0, mean, layout.body_mm), fit)

    def shape(self, points_world_mm: np.ndarray) -> WingShape:
        """(n_markers, 3) world positions (NaN where missing) -> WingShape."""
        points_world_mm = np.ascontiguousarray(points_world_mm, dtype=np.float64)
        if points_world_mm.shape == (len(self.layout), 3):  # the per-set path, compiled
            R, r, body, z = (np.empty((3, 3)), np.empty(3), np.empty(points_world_mm.shape),
                             np.empty(len(self._te)))
            ok, rms, theta, phi, psi = _triad_shape(points_world_mm, self._fit_idx, self._A0T,
                                                    self._A0, self._ca, self._inv_n, self._te,
                                                    self._ref_z, R, r, body, z)
            if ok:  # every fit marker measured
                return WingShape(z, body, BodyFrame(R, r, (theta, phi, psi), rms))
        frame = fit_body_frame(points_world_mm, self.layout, self._fit_idx,
                               reference_body_mm=self.body_mm)
        if frame is None:
            n = len(self.layout)
            return WingShape(np.full(len(self._te), np.nan), np.full((n, 3), np.nan), None)
        body = frame.to_body(points_world_mm)
        return WingShape(body[self._te, 2] - self._ref_z, body, frame)


@njit(cache=True)
def _triad_shape(points_world_mm, fit_idx, A0T, A0, ca, inv_n, te, ref_z, R, r, body, z):
    """Baseline.shape when every fit marker is measured, in one compiled call: the Kabsch
    fit of the centred nominal coordinates A0 (k, 3) (A0T its transpose, ca their mean)
    to the measured fit markers, R = V U^T of H = A0^T B0 = U S V^T (the last axis of V
    flipped if that is a reflection), r_BC = cb - R ca; body = (p - r_BC) R for every
    marker and z = body[te, 2] - ref_z. R, r, body, z written -> (ok, fit RMS [mm], theta,
    phi, psi [rad]); ok False (nothing written) when a fit marker is NaN."""
    k = fit_idx.shape[0]
    B0 = np.empty((k, 3))
    cb = np.zeros(3)
    for q in range(k):
        for a in range(3):
            x = points_world_mm[fit_idx[q], a]
            if np.isnan(x):
                return False, np.nan, np.nan, np.nan, np.nan
            B0[q, a] = x
            cb[a] += x
    for a in range(3):
        cb[a] *= inv_n
    for q in range(k):
        for a in range(3):
            B0[q, a] -= cb[a]
    U, _, Vt = np.linalg.svd(A0T @ B0)
    Rm = Vt.T @ U.T
    if np.linalg.det(Rm) < 0:
        Vt[2] *= -1.0
        Rm = Vt.T @ U.T
    resid = A0 @ Rm.T - B0
    rms = math.sqrt((resid * resid).sum() * inv_n)
    for i in range(3):
        r[i] = cb[i]
        for j in range(3):
            R[i, j] = Rm[i, j]
            r[i] -= Rm[i, j] * ca[j]
    for p in range(points_world_mm.shape[0]):
        for j in range(3):
            acc = 0.0
            for i in range(3):
                acc += (points_world_mm[p, i] - r[i]) * R[i, j]
            body[p, j] = acc
    for s in range(te.shape[0]):
        z[s] = body[te[s], 2] - ref_z[s]
    # euler_from_rotation: R = R_y(theta) R_x(phi) R_z(psi)
    phi = math.asin(min(max(-R[1, 2], -1.0), 1.0))
    theta = math.atan2(R[0, 2], R[2, 2])
    psi = math.atan2(R[1, 0], R[1, 1])
    return True, rms, theta, phi, psi
