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

from irtrack.camera import FIX, Camera
from irtrack.errors import CalibrationError
from irtrack.files import atomic_write, load_toml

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

    @property
    def projection_matrices(self) -> np.ndarray:
        """(n_cams, 3, 4) K [R | t] per camera."""
        return np.stack([c.projection_matrix for c in self.cameras])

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
        """Write the anipose TOML atomically (irtrack.files.atomic_write: an existing file
        is kept as <name>.bak); returns that backup path or None."""
        return atomic_write(path, self.writer(), "calibration file", inputs)

    def writer(self):
        """A writer of the anipose TOML for irtrack.files (atomic_write, Outputs.write)."""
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
