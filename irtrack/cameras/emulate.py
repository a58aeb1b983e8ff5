"""A rig file of pylon emulated cameras that play a dataset's frames (no hardware needed).

One emulated camera per dataset camera (PYLON_CAMEMU must give at least that many), sized
as the dataset's frames, on software trigger (the reader triggers each set when it is ready
for it, so no frame is skipped however slow the host). The emulator plays a folder's images
in name order: a camera folder whose names sort in frame order is played as it is; else
`<rig>.frames/<camera>/<frame:06d>.png` links (or copies) are made beside the rig file.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from irtrack.cameras.backend import BackendMissing, CameraSettings
from irtrack.cameras.rig_file import CameraEntry, RigFile
from irtrack.io.framesource import FrameSource
from irtrack.records.errors import ConfigError, FrameError

EMULATED_PREFIX = "0815-"
EMULATOR_WAIT_S = 30.0  # the emulator decodes each PNG on the host: seconds per set on 2 cores


def emulated_rig(dataset: Path, rig_path: Path) -> RigFile:
    """The RigFile (not yet saved) whose emulated cameras play `dataset`."""
    from irtrack.cameras.pylon import devices
    from irtrack.io.framesource import dataset_fps

    source = FrameSource(dataset)
    try:
        serials = sorted(d.serial for d in devices() if d.serial.startswith(EMULATED_PREFIX))
    except BackendMissing as exc:
        raise ConfigError(f"rig --emulate: {exc}") from None
    if len(serials) < len(source.cameras):
        raise ConfigError(f"rig --emulate: {len(source.cameras)} dataset cameras but"
                          f" {len(serials)} emulated ones; set PYLON_CAMEMU="
                          f"{len(source.cameras)} (or more) in the environment")
    entries = []
    for name, serial in zip(source.cameras, serials, strict=False):
        size = source.image_size_px(name)
        if size is None:
            raise ConfigError(f"rig --emulate: no readable frame of camera {name} in {dataset}")
        image = source.read(next(f for f in source.frames if _has(source, f, name)), name)
        fmt = "Mono8" if image.dtype.itemsize == 1 else "Mono16"
        folder = _played_folder(source, name, Path(rig_path))
        settings = CameraSettings(pixel_format=fmt, roi=(0, 0, size[0], size[1]),
                                  trigger="software", extra={"image_folder": str(folder)})
        entries.append(CameraEntry(name, "pylon", serial, settings))
    return RigFile(entries, frame_rate_hz=dataset_fps(Path(dataset)) or 250.0,
                   max_wait_s=EMULATOR_WAIT_S, path=Path(rig_path))


def _has(source: FrameSource, frame: int, camera: str) -> bool:
    try:
        source.file(frame, camera)
        return True
    except FrameError:
        return False


def _played_folder(source: FrameSource, camera: str, rig_path: Path) -> Path:
    """A folder whose images, in name order, are the camera's frames in frame order."""
    folder = (source.path / camera).resolve()
    frames = [source.file(f, camera) for f in source.frames if _has(source, f, camera)]
    images = sorted(p.name for p in folder.iterdir() if p.is_file())
    if images == sorted(p.name for p in frames) and [p.name for p in frames] == images:
        return folder
    out = rig_path.absolute().with_name(rig_path.name + ".frames") / camera
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    for k, f in enumerate(frames):
        target = out / f"{k:06d}.png"
        try:
            os.link(f, target)
        except OSError:
            shutil.copy2(f, target)
    return out.resolve()
