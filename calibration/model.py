"""The parameter layout of bundle adjustment and its projection with Jacobians.

The optimiser works on a frozen `RigState` (arrays per camera plus the 3-D
points) and a frozen `Layout` (which camera parameters are free); nothing is
mutated: `apply_step` returns a new state. Cameras are rebuilt once at the end
(`RigState.cameras`).

Per-camera step vector, 13 entries (CAMERA_PARAMETERS): a rotation increment
w (3) applied on the left, R' = exp([w]x) R (so the parametrisation never meets
the Rodrigues singularity at pi, cameras looking up have R near a half turn); a
translation increment (3) [scene units, mm with a wand]; focal length f [px]
(fy = aspect * f, aspect fixed); principal point cx, cy [px]; radial k1, k2;
tangential p1, p2. k3 stays as given.

A camera's model is the set of its intrinsics that bundle adjustment moves, by
name (INTRINSICS: f, cx, cy, k1, k2, p1, p2); `free_mask` turns models into the
(n_cams, 13) mask of free parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from irtrack.records.camera import (
    Camera,
    project_camera_points,
    rodrigues_from_rotation,
    rotation_from_rodrigues,
)
from irtrack.records.errors import CalibrationError

CAMERA_PARAMETERS = ("wx", "wy", "wz", "tx", "ty", "tz", "f", "cx", "cy", "k1", "k2", "p1",
                     "p2")
N_CAMERA_PARAMETERS = len(CAMERA_PARAMETERS)
POSE = slice(0, 6)
FOCAL, PRINCIPAL, K1, K2, TANGENTIAL = 6, slice(7, 9), 9, 10, slice(11, 13)
INTRINSICS = CAMERA_PARAMETERS[6:]
INDEX = {name: i for i, name in enumerate(CAMERA_PARAMETERS)}


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices [v]x."""
    v = np.asarray(v, dtype=np.float64)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


@dataclass(frozen=True, eq=False)
class RigState:
    """Cameras and 3-D points as arrays (the optimiser's state).

    Attributes:
        R: (n_cams, 3, 3) R_camera_from_world.
        t: (n_cams, 3) translations [scene units].
        f: (n_cams,) focal length fx [px].
        aspect: (n_cams,) fy / fx (fixed).
        pp: (n_cams, 2) principal point (cx, cy) [px].
        dist: (n_cams, 5) OpenCV (k1, k2, p1, p2, k3).
        points: (n_frames, n_points, 3) calibration points, world [scene units].
        names, sizes: camera names and (w, h) sizes, carried through.
    """

    R: np.ndarray
    t: np.ndarray
    f: np.ndarray
    aspect: np.ndarray
    pp: np.ndarray
    dist: np.ndarray
    points: np.ndarray
    names: tuple[str, ...]
    sizes: tuple[tuple[int, int], ...]

    @staticmethod
    def from_cameras(cameras, points: np.ndarray) -> RigState:
        cams = list(cameras)
        K = np.stack([c.matrix for c in cams])
        return RigState(
            R=np.stack([c.R_camera_from_world for c in cams]),
            t=np.stack([c.tvec_mm for c in cams]),
            f=K[:, 0, 0].copy(),
            aspect=K[:, 1, 1] / K[:, 0, 0],
            pp=K[:, :2, 2].copy(),
            dist=np.stack([c.dist for c in cams]),
            points=np.asarray(points, dtype=np.float64),
            names=tuple(c.name for c in cams),
            sizes=tuple(tuple(c.size_px) for c in cams),
        )

    def camera(self, i: int) -> Camera:
        K = np.array([[self.f[i], 0.0, self.pp[i, 0]],
                      [0.0, self.f[i] * self.aspect[i], self.pp[i, 1]],
                      [0.0, 0.0, 1.0]])
        return Camera(self.names[i], self.sizes[i], K, self.dist[i],
                      rodrigues_from_rotation(self.R[i]), self.t[i])

    @property
    def cameras(self) -> list[Camera]:
        return [self.camera(i) for i in range(len(self.names))]

    @property
    def centers(self) -> np.ndarray:
        """(n_cams, 3) optical centres -R^T t, world."""
        return -np.einsum("cji,cj->ci", self.R, self.t)

    def with_points(self, points: np.ndarray) -> RigState:
        return replace(self, points=np.asarray(points, dtype=np.float64))

    def transformed(self, R_new_from_old: np.ndarray, t_new: np.ndarray,
                    scale: float = 1.0) -> RigState:
        """The same scene in a new world frame X_new = scale R X_old + t_new."""
        Rn = np.asarray(R_new_from_old, float)
        R = self.R @ Rn.T
        t = scale * self.t - np.einsum("cij,j->ci", R, np.asarray(t_new, float))
        points = scale * self.points @ Rn.T + t_new
        return replace(self, R=R, t=t, points=points)


def apply_step(state: RigState, d_cam: np.ndarray, d_points: np.ndarray) -> RigState:
    """New state after increments d_cam (n_cams, 13) and d_points (n_frames, n_points, 3)."""
    R = np.stack([rotation_from_rodrigues(w) @ r for w, r in zip(d_cam[:, :3], state.R,
                                                                 strict=True)])
    dist = state.dist.copy()
    dist[:, 0] += d_cam[:, K1]
    dist[:, 1] += d_cam[:, K2]
    dist[:, 2:4] += d_cam[:, TANGENTIAL]
    return replace(state, R=R, t=state.t + d_cam[:, 3:6], f=state.f + d_cam[:, FOCAL],
                   pp=state.pp + d_cam[:, PRINCIPAL], dist=dist,
                   points=state.points + d_points)


def camera_runs(cam: np.ndarray) -> list[tuple[int, slice | np.ndarray]]:
    """(camera, its observations) pairs: slices when `cam` is sorted (observations come
    camera by camera, calibration.bundle.Observations), boolean masks otherwise."""
    cam = np.asarray(cam)
    if len(cam) == 0:
        return []
    if np.all(cam[1:] >= cam[:-1]):
        starts = np.flatnonzero(np.r_[True, cam[1:] != cam[:-1]])
        ends = np.r_[starts[1:], len(cam)]
        return [(int(cam[a]), slice(a, b)) for a, b in zip(starts, ends, strict=True)]
    return [(int(c), cam == c) for c in np.unique(cam)]


def project(state: RigState, cam: np.ndarray, points_world: np.ndarray,
            jacobians: bool = False):
    """Project points through their cameras.

    Args:
        state: cameras.
        cam: (n,) camera index of each observation.
        points_world: (n, 3) world points.
        jacobians: also return d uv / d camera step (n, 2, 13) and d uv / d point (n, 2, 3).

    Returns:
        uv (n, 2) distorted pixels (NaN at or behind the camera)[, J_cam, J_point].
    """
    Xc = np.empty_like(points_world, dtype=np.float64)
    runs = camera_runs(cam)
    for c, mine in runs:  # per camera: one small matrix product
        Xc[mine] = points_world[mine] @ state.R[c].T + state.t[c]
    k1, k2, p1, p2, k3 = dist = [state.dist[cam, i] for i in range(5)]
    f = state.f[cam]
    fy = f * state.aspect[cam]
    uv = project_camera_points(Xc, f, fy, state.pp[cam, 0], state.pp[cam, 1], dist)
    if not jacobians:
        return uv
    # the Jacobian path: the same stages, differentiated
    z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = np.where(z > 0, 1.0 / z, np.nan)
    x, y = Xc[:, 0] * inv_z, Xc[:, 1] * inv_z
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    n = len(cam)
    # d(xd, yd) / d(x, y): the distortion Jacobian
    dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    a = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
    b = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
    d = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
    # d uv / d Xc = diag(f, fy) @ D @ [[1/z, 0, -x/z], [0, 1/z, -y/z]]
    duv_dxy = np.empty((n, 2, 2))
    duv_dxy[:, 0, 0], duv_dxy[:, 0, 1] = f * a, f * b
    duv_dxy[:, 1, 0], duv_dxy[:, 1, 1] = fy * b, fy * d
    dxy_dXc = np.zeros((n, 2, 3))
    dxy_dXc[:, 0, 0] = inv_z
    dxy_dXc[:, 1, 1] = inv_z
    dxy_dXc[:, 0, 2] = -x * inv_z
    dxy_dXc[:, 1, 2] = -y * inv_z
    duv_dXc = duv_dxy @ dxy_dXc
    J_point = np.empty((n, 2, 3))
    for c, mine in runs:
        J_point[mine] = duv_dXc[mine] @ state.R[c]
    J_cam = np.zeros((n, 2, N_CAMERA_PARAMETERS))
    # R' = exp([w]x) R: d(R X)/dw = -[R X]x
    RX = Xc - state.t[cam]
    J_cam[:, :, 0:3] = -duv_dXc @ skew(RX)
    J_cam[:, :, 3:6] = duv_dXc
    J_cam[:, 0, FOCAL] = xd
    J_cam[:, 1, FOCAL] = state.aspect[cam] * yd
    J_cam[:, 0, 7] = 1.0
    J_cam[:, 1, 8] = 1.0
    J_cam[:, 0, K1], J_cam[:, 1, K1] = f * x * r2, fy * y * r2
    J_cam[:, 0, K2], J_cam[:, 1, K2] = f * x * r2 * r2, fy * y * r2 * r2
    J_cam[:, 0, 11], J_cam[:, 1, 11] = f * 2.0 * x * y, fy * (r2 + 2.0 * y * y)
    J_cam[:, 0, 12], J_cam[:, 1, 12] = f * (r2 + 2.0 * x * x), fy * 2.0 * x * y
    return uv, J_cam, J_point


def check_model(names, where: str = "model") -> tuple[str, ...]:
    """Validate intrinsic names -> a tuple in INTRINSICS order; cx/cy and p1/p2 go in pairs."""
    names = set(names)
    unknown = sorted(names - set(INTRINSICS))
    if unknown:
        raise CalibrationError(f"{where}: unknown parameter(s) {', '.join(unknown)}; choose"
                               f" from {', '.join(INTRINSICS)} (pp = cx,cy)")
    for a, b in (("cx", "cy"), ("p1", "p2")):
        if (a in names) != (b in names):
            raise CalibrationError(f"{where}: {a} and {b} are freed together; give both or"
                                   " neither")
    return tuple(n for n in INTRINSICS if n in names)


def free_mask(n_cams: int, gauge_camera: int | None, models=("f", "k1")) -> np.ndarray:
    """(n_cams, 13) bool: which camera parameters bundle adjustment moves.

    Args:
        n_cams: number of cameras.
        gauge_camera: the camera whose pose is fixed (6 of the 7 gauge freedoms; the
            scale is fixed by the wand or by a baseline prior); None when a surveyed
            target fixes the gauge and every pose is free.
        models: the intrinsics to free, one collection of names for every camera or a
            sequence of n_cams collections (one per camera).
    """
    if len(models) == n_cams and all(not isinstance(m, str) for m in models):
        per_camera = [check_model(m) for m in models]
    else:
        per_camera = [check_model(models)] * n_cams
    mask = np.zeros((n_cams, N_CAMERA_PARAMETERS), dtype=bool)
    mask[:, POSE] = True
    if gauge_camera is not None:
        mask[gauge_camera, POSE] = False
    for c, model in enumerate(per_camera):
        mask[c, [INDEX[n] for n in model]] = True
    return mask


def model_of(mask_row: np.ndarray) -> tuple[str, ...]:
    """The freed intrinsics of one camera's mask row, in INTRINSICS order."""
    return tuple(n for n in INTRINSICS if mask_row[INDEX[n]])
