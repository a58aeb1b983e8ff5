"""A rig: an ordered set of cameras, saved as TOML in the anipose layout.

File layout (read by `aniposelib.CameraGroup.load`):

    [cam_0]
    name = "cam0"
    size = [2048, 2048]
    matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    distortions = [k1, k2, p1, p2, k3]
    rotation = [rx, ry, rz]        # Rodrigues, world -> camera
    translation = [tx, ty, tz]     # mm
    [metadata]
    units = "mm"
    ...

Tables are ordered by the integer in `cam_<i>` (aniposelib sorts the keys as
strings, which agrees for up to 10 cameras).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomli_w

from irtrack.records.camera import FIX, Camera
from irtrack.records.camera_kernels import UNDISTORT_ITERATIONS, project_pixels, undistort_pixels
from irtrack.records.errors import CalibrationError
from irtrack.records.file_safety import atomic_write, load_toml

ARBITRARY_UNITS = "arbitrary"  # irtrack-calibrate --no-wand: "arbitrary (no wand)"


@dataclass(frozen=True, eq=False)
class Rig:
    """Ordered cameras plus free-form metadata (a TOML-serialisable dict)."""

    cameras: tuple[Camera, ...]
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        cams = tuple(self.cameras)
        if len(cams) < 2:
            raise CalibrationError(
                f"a rig needs at least 2 cameras to triangulate, found {len(cams)}"
            )
        names = [c.name for c in cams]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise CalibrationError(f"camera names must be unique; repeated: {', '.join(dupes)}")
        object.__setattr__(self, "cameras", cams)
        object.__setattr__(self, "metadata", dict(self.metadata))

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self):
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        if isinstance(key, str):
            for cam in self.cameras:
                if cam.name == key:
                    return cam
            raise KeyError(f"no camera named {key!r}; the rig has {', '.join(self.names)}")
        return self.cameras[key]

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def project(self, points_world_mm: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (n_cams, ..., 2) distorted pixels, NaN behind a camera."""
        return np.stack([c.project(points_world_mm) for c in self.cameras])

    def subset(self, names: list[str]) -> Rig:
        """A rig of the named cameras, in the given order."""
        return Rig(tuple(self[n] for n in names), self.metadata)

    def replace_cameras(self, cameras: list[Camera]) -> Rig:
        return Rig(tuple(cameras), self.metadata)

    # -- TOML
    def to_toml_dict(self) -> dict:
        out = {f"cam_{i}": cam.to_dict() for i, cam in enumerate(self.cameras)}
        out["metadata"] = {"units": "mm", **self.metadata}
        return out

    def save(self, path: str | os.PathLike, inputs=()) -> Path | None:
        """Write the anipose TOML atomically (file_safety.atomic_write: an existing file is kept
        as <name>.bak); returns that backup path or None."""
        return atomic_write(path, self.writer(), "calibration file", inputs)

    def writer(self):
        """A writer of the anipose TOML for irtrack.io.files (atomic_write, Outputs.write)."""
        return lambda tmp: Path(tmp).write_bytes(tomli_w.dumps(self.to_toml_dict()).encode())

    @staticmethod
    def from_toml_dict(doc: dict, where: str = "calibration") -> Rig:
        keys = [k for k in doc if k != "metadata"]
        bad = [k for k in keys if not (k.startswith("cam_") and k[4:].isdigit())
               or not isinstance(doc[k], dict)]
        if bad:
            raise CalibrationError(
                f"{where}: unexpected table(s) {', '.join(bad)}; expected [cam_0], [cam_1], ..."
                f" and [metadata] (anipose layout): {FIX}"
            )
        if len(keys) < 2:
            raise CalibrationError(
                f"{where}: {len(keys)} camera table(s) ([cam_0], [cam_1], ...); a rig needs at"
                " least 2 cameras to triangulate: pass the whole calibration file of the rig"
                " (irtrack-calibrate writes one)")
        keys.sort(key=lambda k: int(k[4:]))
        metadata = doc.get("metadata", {})
        if not isinstance(metadata, dict):
            raise CalibrationError(f"{where}: [metadata] must be a table, found {metadata!r};"
                                   f" {FIX}")
        units = metadata.get("units", "mm")
        if units != "mm" and not str(units).startswith(ARBITRARY_UNITS):
            raise CalibrationError(
                f"{where}: [metadata] units = {units!r}; irtrack reads translations in mm:"
                " convert them to mm and set units = \"mm\"")
        if units != "mm":
            warnings.warn(f"{where}: units = {units!r}: a calibration without a wand has no"
                          " scale, so lengths measured with it are not in mm", stacklevel=3)
        cameras = tuple(Camera.from_dict(doc[k], where=f"{where} [{k}]") for k in keys)
        try:  # units kept unless mm (to_toml_dict writes mm by default)
            return Rig(cameras, {k: v for k, v in metadata.items() if (k, v) != ("units", "mm")})
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}; {FIX}") from None

    @staticmethod
    def load(path: str | os.PathLike) -> Rig:
        """Read a calibration TOML; every problem raises CalibrationError naming the file."""
        doc = load_toml(path, "calibration file", CalibrationError,
                        "make one with irtrack-calibrate")
        return Rig.from_toml_dict(doc, where=str(path))


@dataclass(frozen=True, eq=False)
class RigArrays:
    """A rig as stacked arrays, for batched projection and triangulation.

    Attributes:
        names: camera names, in rig order.
        extrinsics: (n_cams, 3, 4) [R | t], world [mm] -> camera [mm].
        matrix: (n_cams, 3, 3) intrinsic matrices K [px].
        dist: (5, n_cams, 1) distortion coefficients, transposed so that
            `project_camera_points` broadcasts them per camera.
        focal_px: (n_cams,) mean focal length [px], converts normalised errors to px.
        size_px: (n_cams, 2) sensor (width, height) [px].
    """

    names: tuple[str, ...]
    extrinsics: np.ndarray
    matrix: np.ndarray
    dist: np.ndarray
    focal_px: np.ndarray
    size_px: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "dist_rows", np.ascontiguousarray(self.dist[:, :, 0].T))
        object.__setattr__(self, "_RT", self.extrinsics[:, :3, :3].transpose(0, 2, 1).copy())
        object.__setattr__(self, "_t", self.extrinsics[:, None, :, 3].copy())
        object.__setattr__(self, "normal_basis", normal_basis(self.extrinsics))

    @staticmethod
    def from_rig(rig: Rig) -> RigArrays:
        return RigArrays(
            names=tuple(rig.names),
            extrinsics=np.stack([c.extrinsic_matrix for c in rig]),
            matrix=np.stack([c.matrix for c in rig]),
            dist=np.stack([c.dist for c in rig]).T[:, :, None].copy(),
            focal_px=np.array([c.focal_px for c in rig]),
            size_px=np.array([c.size_px for c in rig], dtype=np.float64),
        )

    def __len__(self) -> int:
        return len(self.names)

    def subset(self, index: np.ndarray) -> RigArrays:
        """The cameras at `index` (int array), in that order."""
        index = np.asarray(index, dtype=np.int64)
        return RigArrays(tuple(self.names[i] for i in index), self.extrinsics[index],
                         self.matrix[index], self.dist[:, index], self.focal_px[index],
                         self.size_px[index])

    def to_camera(self, points_world_mm: np.ndarray) -> np.ndarray:
        """(n, 3) or (n_cams, n, 3) world points -> (n_cams, n, 3) camera-frame points [mm]."""
        return points_world_mm @ self._RT + self._t

    def project_normalised(self, points_world_mm: np.ndarray) -> np.ndarray:
        """(n, 3) world points -> (n_cams, n, 2) ideal normalised coordinates; NaN if z <= 0."""
        xc = self.to_camera(points_world_mm)
        z = xc[..., 2:3]
        z = np.where(z > 0, z, np.nan)
        return xc[..., :2] / z

    def project(self, points_world_mm: np.ndarray) -> np.ndarray:
        """(n, 3) world points [mm] -> (n_cams, n, 2) distorted pixels (as Camera.project:
        camera.project_camera_points in compiled code); NaN behind a camera or for a NaN
        point."""
        points = np.ascontiguousarray(points_world_mm, dtype=np.float64).reshape(-1, 3)
        out = np.empty((len(self.names), len(points), 2))
        project_pixels(self.extrinsics, self.matrix, self.dist_rows, points, out)
        return out

    def undistort(self, pixels: np.ndarray, counts: np.ndarray | None = None) -> np.ndarray:
        """(n_cams, n, 2) distorted pixels -> (n_cams, n, 2) ideal normalised; NaN stays NaN,
        and so does every pixel of camera c beyond its first counts[c] (n_cams,) when given.

        cv2.undistortPoints' fixed point, 10 steps (2e-13 px on the default lens), in
        compiled code (camera_kernels.undistort_pixels: the same operations and bits)."""
        pixels = np.ascontiguousarray(pixels, dtype=np.float64)
        if counts is None:
            counts = np.full(len(self.names), pixels.shape[1], np.int64)
        out = np.empty_like(pixels)
        undistort_pixels(self.matrix, self.dist_rows, pixels, np.asarray(counts, np.int64),
                         UNDISTORT_ITERATIONS, out)
        return out

    def undistort_camera(self, k: int, pixels: np.ndarray) -> np.ndarray:
        """(n, 2) distorted pixels of camera k -> (n, 2) ideal normalised."""
        pixels = np.ascontiguousarray(pixels, dtype=np.float64).reshape(1, -1, 2)
        out = np.empty_like(pixels)
        undistort_pixels(self.matrix[k:k + 1], self.dist_rows[k:k + 1], pixels,
                         np.array([pixels.shape[1]]), UNDISTORT_ITERATIONS, out)
        return out[0]


def normal_basis(extrinsics: np.ndarray) -> np.ndarray:
    """(4 C, 16) per-camera 4 x 4 blocks that assemble the DLT normal matrix A^T A.

    With rows a_x = x P2 - P0 and a_y = y P2 - P1 of view k (weight w_k):
    w^2 (a_x a_x^T + a_y a_y^T) = w^2 [(x^2 + y^2) P2 P2^T - x (P2 P0^T + P0 P2^T)
    - y (P2 P1^T + P1 P2^T) + P0 P0^T + P1 P1^T], so A^T A of every point is one
    (n, 4 C) @ (4 C, 16) product of per-view coefficients with these blocks.
    """
    P0, P1, P2 = extrinsics[:, 0], extrinsics[:, 1], extrinsics[:, 2]

    def outer(a, b):
        return a[:, :, None] * b[:, None, :]

    blocks = [outer(P2, P2), outer(P2, P0) + outer(P0, P2), outer(P2, P1) + outer(P1, P2),
              outer(P0, P0) + outer(P1, P1)]
    return np.concatenate([blk.reshape(len(extrinsics), 16) for blk in blocks])
