"""Pinhole camera with OpenCV distortion, and a rig of cameras.

Conventions (DESIGN.md):
- world-to-camera `x_cam = R @ X + t`, millimetres; R from a Rodrigues vector.
- distortion (k1, k2, p1, p2, k3) exactly as OpenCV's `projectPoints`.
- pixels are (u, v) = (column, row) with the centre of the top-left pixel at
  (0, 0), as OpenCV.
- arrays broadcast over leading dimensions: `(..., 3) -> (..., 2)`; NaN in, NaN
  out; points at or behind the camera (z <= 0) project to NaN.

The projection is built from small pure stages, each usable alone:
`world_to_camera` -> `camera_to_normalised` -> `distort_normalised` ->
`normalised_to_pixels`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from irtrack.records.errors import CalibrationError, ShapeError
from irtrack.records.values import numbers, text

FIX = "correct the file, or make a new calibration with irtrack-calibrate"
ROTATION_TOLERANCE = 1e-6  # max |R R^T - I| of a rotation matrix

# ---------------------------------------------------------------- pure stages


def rotation_from_rodrigues(rvec: np.ndarray) -> np.ndarray:
    """(3,) axis * angle [rad] -> (3, 3) rotation matrix (Rodrigues formula)."""
    rvec = np.asarray(rvec, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(rvec))
    if theta < 1e-15:
        return np.eye(3)
    k = rvec / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * kx + (1.0 - np.cos(theta)) * (kx @ kx)


def rodrigues_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (3,) Rodrigues vector (OpenCV's, robust near pi)."""
    rvec, _ = cv2.Rodrigues(np.asarray(rotation, dtype=np.float64))
    return rvec.reshape(3)


def rotation_error(rotation: np.ndarray) -> str | None:
    """Why a (3, 3) array is not a rotation matrix (orthonormal, det +1), or None."""
    R = np.asarray(rotation, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return f"expected a finite 3 x 3 matrix, found shape {R.shape}"
    off = float(np.max(np.abs(R @ R.T - np.eye(3))))
    if off > ROTATION_TOLERANCE:
        return f"not orthonormal (max |R R^T - I| = {off:.3g})"
    if np.linalg.det(R) < 0:
        return "a reflection (det -1), not a rotation"
    return None


def camera_to_normalised(points_camera: np.ndarray) -> np.ndarray:
    """(..., 3) points in the camera frame -> (..., 2) normalised x/z, y/z.

    Points with z <= 0 (at or behind the camera) give NaN.
    """
    z = points_camera[..., 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = points_camera[..., :2] / z
    return np.where(z > 0, xy, np.nan)


def distort_normalised(normalised: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(..., 2) ideal normalised coordinates -> (..., 2) distorted (OpenCV model).

    dist = (k1, k2, p1, p2, k3).
    """
    k1, k2, p1, p2, k3 = dist
    x = normalised[..., 0]
    y = normalised[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def _distortion_jacobian(x, y, dist):
    """d(xd, yd)/d(x, y) of `distort_normalised`, each (...,)."""
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    dxx = radial + 2.0 * x * x * dradial_dr2 + 2.0 * p1 * y + 6.0 * p2 * x
    dxy = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y
    dyx = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y
    dyy = radial + 2.0 * y * y * dradial_dr2 + 6.0 * p1 * y + 2.0 * p2 * x
    return dxx, dxy, dyx, dyy


def undistort_normalised(
    distorted: np.ndarray, dist: np.ndarray, iterations: int = 20, tol: float = 1e-14
) -> np.ndarray:
    """Invert `distort_normalised` by Newton's method: (..., 2) -> (..., 2).

    Converges to ~1e-15 in a few steps for the mild distortion of machine-vision
    lenses; NaN stays NaN.
    """
    distorted = np.asarray(distorted, dtype=np.float64)
    if not np.any(dist):
        return distorted.copy()
    x = distorted[..., 0].copy()
    y = distorted[..., 1].copy()
    for _ in range(iterations):
        d = distort_normalised(np.stack([x, y], axis=-1), dist)
        ex = d[..., 0] - distorted[..., 0]
        ey = d[..., 1] - distorted[..., 1]
        a, b, c, e = _distortion_jacobian(x, y, dist)
        det = a * e - b * c
        x = x - (e * ex - b * ey) / det
        y = y - (a * ey - c * ex) / det
        if np.nanmax(np.abs(ex), initial=0.0) < tol and np.nanmax(np.abs(ey), initial=0.0) < tol:
            break
    return np.stack([x, y], axis=-1)


def normalised_to_pixels(normalised: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """(..., 2) normalised (distorted) coordinates -> (..., 2) pixels via K."""
    u = matrix[0, 0] * normalised[..., 0] + matrix[0, 1] * normalised[..., 1] + matrix[0, 2]
    v = matrix[1, 1] * normalised[..., 1] + matrix[1, 2]
    return np.stack([u, v], axis=-1)


def project_camera_points(points_camera_mm: np.ndarray, fx, fy, cx, cy, dist,
                          skew=0.0) -> np.ndarray:
    """(..., 3) camera-frame points [mm] -> (..., 2) distorted pixels; NaN if z <= 0.

    The one projection of the package, batched: the intrinsics fx, fy, cx, cy, skew [px]
    and each of dist = (k1, k2, p1, p2, k3) broadcast against the leading dimensions of
    the points: scalars for one camera, (n_cams, 1) arrays for (n_cams, n, 3) points,
    (n,) arrays for one camera per point. The stages `camera_to_normalised`,
    `distort_normalised` and `normalised_to_pixels` fused, operation for operation (the
    same bits), without their intermediate stacked arrays.
    """
    z = points_camera_mm[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = points_camera_mm[..., 0] / z
        y = points_camera_mm[..., 1] / z
    behind = ~(z > 0)
    if np.any(behind):
        x = np.where(behind, np.nan, x)
        y = np.where(behind, np.nan, y)
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    u = fx * xd + skew * yd + cx
    v = fy * yd + cy
    out = np.empty(np.broadcast(u, v).shape + (2,))
    out[..., 0] = u
    out[..., 1] = v
    return out


def pixels_to_normalised(pixels: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """(..., 2) pixels -> (..., 2) normalised (still distorted) coordinates."""
    y = (pixels[..., 1] - matrix[1, 2]) / matrix[1, 1]
    x = (pixels[..., 0] - matrix[0, 2] - matrix[0, 1] * y) / matrix[0, 0]
    return np.stack([x, y], axis=-1)


# ---------------------------------------------------------------- camera


def _as_array(value, shape: tuple, name: str, camera: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"camera '{camera}': {name} is not numeric ({value!r})") from exc
    if array.shape != shape:
        raise CalibrationError(
            f"camera '{camera}': {name} expected shape {shape} but found {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise CalibrationError(f"camera '{camera}': {name} has non-finite values {array.tolist()}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera (immutable; `with_*` methods return new cameras).

    Attributes:
        name: unique name, also the frame folder name.
        size_px: (width, height) in pixels.
        matrix: (3, 3) intrinsic matrix K [px].
        dist: (5,) OpenCV distortion (k1, k2, p1, p2, k3).
        rvec: (3,) Rodrigues vector of R_camera_from_world [rad].
        tvec_mm: (3,) translation t of x_cam = R X + t [mm].
    """

    name: str
    size_px: tuple[int, int]
    matrix: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    rvec: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tvec_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise CalibrationError(f"camera name must be a non-empty string, found {self.name!r}")
        try:
            raw = np.asarray(self.size_px, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raw = np.zeros(0)
        if raw.size != 2 or not np.all(np.isfinite(raw)) or np.any(raw != np.round(raw)) \
                or raw.min() <= 0:
            raise CalibrationError(
                f"camera '{self.name}': size expected [width, height], whole pixels > 0, found"
                f" {self.size_px!r}"
            )
        size = tuple(int(s) for s in raw)
        object.__setattr__(self, "size_px", size)
        matrix = _as_array(self.matrix, (3, 3), "matrix", self.name)
        if matrix[0, 0] <= 0 or matrix[1, 1] <= 0 or matrix[2, 2] != 1 or np.any(matrix[1:, 0]):
            raise CalibrationError(
                f"camera '{self.name}': matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
                f" with fx, fy > 0, found {matrix.tolist()}"
            )
        object.__setattr__(self, "matrix", matrix)
        dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)
        if dist.size < 5:  # OpenCV allows 4 coefficients; pad to (k1, k2, p1, p2, k3)
            dist = np.concatenate([dist, np.zeros(5 - dist.size)])
        object.__setattr__(self, "dist", _as_array(dist, (5,), "distortions", self.name))
        object.__setattr__(self, "rvec", _as_array(self.rvec, (3,), "rotation", self.name))
        object.__setattr__(self, "tvec_mm", _as_array(self.tvec_mm, (3,), "translation", self.name))

    # -- derived quantities
    @property
    def R_camera_from_world(self) -> np.ndarray:
        """(3, 3) rotation taking world vectors into the camera frame."""
        return rotation_from_rodrigues(self.rvec)

    @property
    def center_world_mm(self) -> np.ndarray:
        """(3,) optical centre in the world frame: -R^T t [mm]."""
        return -self.R_camera_from_world.T @ self.tvec_mm

    @property
    def focal_px(self) -> float:
        """Mean of fx and fy [px]."""
        return 0.5 * float(self.matrix[0, 0] + self.matrix[1, 1])

    @property
    def extrinsic_matrix(self) -> np.ndarray:
        """(3, 4) [R | t], world -> camera [mm]."""
        return np.hstack([self.R_camera_from_world, self.tvec_mm[:, None]])

    @property
    def projection_matrix(self) -> np.ndarray:
        """(3, 4) P = K [R | t]: world [mm] -> undistorted homogeneous pixels."""
        return self.matrix @ self.extrinsic_matrix

    # -- stages
    def world_to_camera(self, points_world_mm: np.ndarray) -> np.ndarray:
        """(..., 3) world points [mm] -> (..., 3) camera-frame points [mm]."""
        points_world_mm = np.asarray(points_world_mm, dtype=np.float64)
        if points_world_mm.ndim == 0 or points_world_mm.shape[-1] != 3:
            raise ShapeError(
                f"points_world_mm: expected shape (..., 3) but found {points_world_mm.shape}"
            )
        return points_world_mm @ self.R_camera_from_world.T + self.tvec_mm

    def project(self, points_world_mm: np.ndarray) -> np.ndarray:
        """(..., 3) world points [mm] -> (..., 2) distorted pixels; NaN if z <= 0."""
        K = self.matrix
        return project_camera_points(self.world_to_camera(points_world_mm), K[0, 0], K[1, 1],
                                     K[0, 2], K[1, 2], self.dist, K[0, 1])

    def project_undistorted(self, points_world_mm: np.ndarray) -> np.ndarray:
        """(..., 3) world points [mm] -> (..., 2) ideal normalised coordinates."""
        return camera_to_normalised(self.world_to_camera(points_world_mm))

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """(..., 2) distorted pixels -> (..., 2) ideal normalised coordinates."""
        pixels = np.asarray(pixels, dtype=np.float64)
        return undistort_normalised(pixels_to_normalised(pixels, self.matrix), self.dist)

    def rays_world(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 2) distorted pixels -> (origin (3,), unit directions (..., 3)) in world."""
        normalised = self.undistort_pixels(pixels)
        directions_camera = np.concatenate(
            [normalised, np.ones(normalised.shape[:-1] + (1,))], axis=-1
        )
        directions = directions_camera @ self.R_camera_from_world  # R^T d, row-wise
        directions /= np.linalg.norm(directions, axis=-1, keepdims=True)
        return self.center_world_mm, directions

    def in_image(self, pixels: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """(..., 2) pixels -> (...,) bool, inside the sensor by `margin_px`; NaN -> False."""
        w, h = self.size_px
        u, v = pixels[..., 0], pixels[..., 1]
        with np.errstate(invalid="ignore"):
            return (
                (u >= -0.5 + margin_px)
                & (u <= w - 0.5 - margin_px)
                & (v >= -0.5 + margin_px)
                & (v <= h - 0.5 - margin_px)
            )

    # -- edits return new cameras
    def with_pose(self, rvec: np.ndarray, tvec_mm: np.ndarray) -> Camera:
        return replace(self, rvec=np.asarray(rvec, float), tvec_mm=np.asarray(tvec_mm, float))

    def with_intrinsics(self, matrix: np.ndarray | None = None, dist: np.ndarray | None = None):
        return replace(
            self,
            matrix=self.matrix if matrix is None else np.asarray(matrix, float),
            dist=self.dist if dist is None else np.asarray(dist, float),
        )

    @staticmethod
    def from_pose(
        name: str,
        size_px: tuple[int, int],
        matrix: np.ndarray,
        R_camera_from_world: np.ndarray,
        center_world_mm: np.ndarray,
        dist: np.ndarray | None = None,
    ) -> Camera:
        """Build a camera from its orientation and optical centre in the world."""
        R = np.asarray(R_camera_from_world, dtype=np.float64)
        problem = rotation_error(R)
        if problem:
            raise CalibrationError(f"camera '{name}': R_camera_from_world is {problem}")
        t = -R @ np.asarray(center_world_mm, dtype=np.float64)
        return Camera(name, size_px, matrix, np.zeros(5) if dist is None else dist,
                      rodrigues_from_rotation(R), t)

    def to_dict(self) -> dict:
        """The anipose camera table: name, size, matrix, distortions, rotation, translation."""
        return {
            "name": self.name,
            "size": [int(s) for s in self.size_px],
            "matrix": self.matrix.tolist(),
            "distortions": self.dist.tolist(),
            "rotation": self.rvec.tolist(),
            "translation": self.tvec_mm.tolist(),
        }

    @staticmethod
    def from_dict(table: dict, where: str = "camera") -> Camera:
        """A camera from its anipose table; every problem raises CalibrationError naming
        `where` (the file and table), the key and the fix."""
        missing = [k for k in ("name", "size", "matrix", "distortions", "rotation",
                               "translation") if k not in table]
        if missing:
            raise CalibrationError(
                f"{where}: missing key(s) {', '.join(missing)}; each camera table needs name,"
                f" size, matrix, distortions, rotation, translation (anipose layout): {FIX}"
            )
        err = {"error": CalibrationError, "fix": FIX}
        name = text(table["name"], f"{where} name", **err)
        numbers(table["size"], (2,), f"{where} size ([width, height] in px)", **err)
        matrix = numbers(table["matrix"], (3, 3), f"{where} matrix", **err)
        dist = table["distortions"]
        n_dist = len(dist) if isinstance(dist, list) and len(dist) in (4, 5) else 5
        dist = numbers(dist, (n_dist,), f"{where} distortions (k1, k2, p1, p2[, k3])", **err)
        rotation = table["rotation"]
        if isinstance(rotation, list) and len(rotation) == 3 and all(
                isinstance(r, list) for r in rotation):
            problem = rotation_error(numbers(rotation, (3, 3), f"{where} rotation", **err))
            raise CalibrationError(
                f"{where} rotation: expected the Rodrigues vector [rx, ry, rz] of"
                " R_camera_from_world (anipose layout), found a 3 x 3 matrix"
                + (f" that is {problem}" if problem else "")
                + "; convert a rotation matrix with cv2.Rodrigues, or recalibrate")
        rvec = numbers(rotation, (3,), f"{where} rotation (Rodrigues vector, rad)", **err)
        tvec = numbers(table["translation"], (3,), f"{where} translation (mm)", **err)
        try:
            return Camera(name=name, size_px=tuple(table["size"]), matrix=matrix, dist=dist,
                          rvec=rvec, tvec_mm=tvec)
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}; {FIX}") from None


def look_at_rotation(center_world_mm, target_world_mm, up_world=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(3, 3) R_camera_from_world of a camera at `center` whose optical axis (+z)
    points at `target`; image rows (+y) point as close to -up as possible."""
    z = np.asarray(target_world_mm, float) - np.asarray(center_world_mm, float)
    z /= np.linalg.norm(z)
    up = np.asarray(up_world, float)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking along up: pick any perpendicular
        x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.vstack([x, y, z])
