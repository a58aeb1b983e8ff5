"""Static masks: the bright spots a rig sees without the markers, left out of detection.

Takes frames of the rig without the wing (a frame folder: <dir>/<camera>/<frame>.png)
and gives per camera a mask, (h, w) bool, of the pixels bright (> the frame's detection
threshold, irtrack.detect.levels) in at least `min_share` of the frames, grown by
`grow_px` (a lamp, a hot pixel, a reflection of a fixed light; Motive's "block visible
markers"). A moving glint is bright in few frames and stays unmasked.

`StaticMasks.build(frames_dir, cameras)`, `save(path)` / `load(path)` (one .npz of
packed bits per camera, written atomically, the old file kept as a backup),
`masks_path(calibration)` the file beside a calibration, and `keep(camera_index,
uv_px)`: which observations (n, 2) [px] lie outside the camera's mask. The tracker
applies it to every frame set's observations, whatever the input (images, object
frames, detections).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from irtrack.pipeline.tracker_inputs import SetObservations
from irtrack.records.errors import ConfigError, FrameError
from irtrack.records.file_safety import atomic_write

MIN_SHARE = 0.5
GROW_PX = 3
MAX_MASK_FRAMES = 100


@dataclass(frozen=True, eq=False)
class StaticMasks:
    """Per camera name a (h, w) bool mask (True = left out)."""

    masks: dict

    @staticmethod
    def build(frames_dir: str | Path, cameras: list[str], min_share: float = MIN_SHARE,
              grow_px: int = GROW_PX, max_frames: int = MAX_MASK_FRAMES) -> StaticMasks:
        """Masks of the static bright spots in up to max_frames frames (evenly spread) of
        a folder without the markers; FrameError when it lacks one of the cameras."""
        from irtrack.detect.levels import estimate_levels
        from irtrack.io.framesource import FrameSource

        source = FrameSource(frames_dir)
        missing = [c for c in cameras if c not in source.cameras]
        if missing:
            raise FrameError(f"--mask-from {frames_dir}: no frames of camera(s) {missing} (it"
                             f" has {source.cameras}); record every camera without the wing")
        frames = source.frames
        if len(frames) > max_frames:
            frames = [frames[i] for i in np.linspace(0, len(frames) - 1, max_frames).astype(int)]
        counts: dict = {}
        for frame in frames:
            for cam, image in source.read_set(frame).items():
                if cam not in cameras:
                    continue
                bright = image > estimate_levels(image, camera=cam).threshold_dn
                counts[cam] = counts.get(cam, 0) + bright.astype(np.uint16)
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow_px + 1, 2 * grow_px + 1))
        masks = {}
        for cam in cameras:
            static = (counts[cam] >= max(1.0, min_share * len(frames))).astype(np.uint8)
            masks[cam] = cv2.dilate(static, disc).astype(bool)
        return StaticMasks(masks)

    def save(self, path: str | Path) -> None:
        """One .npz: per camera its packed bits and shape; atomic, the old file kept."""
        arrays = {}
        for cam, m in self.masks.items():
            arrays[f"{cam}__bits"] = np.packbits(m.ravel())
            arrays[f"{cam}__shape"] = np.array(m.shape, np.int64)

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)

        atomic_write(Path(path), write, "static masks")

    @staticmethod
    def load(path: str | Path) -> StaticMasks:
        """ConfigError naming the file when it is not a masks file."""
        try:
            with np.load(Path(path)) as z:
                masks = {}
                for key in z.files:
                    if key.endswith("__shape"):
                        cam = key[: -len("__shape")]
                        h, w = (int(v) for v in z[key])
                        masks[cam] = np.unpackbits(z[f"{cam}__bits"])[: h * w].reshape(h, w
                                                                                     ).astype(bool)
        except (OSError, ValueError, KeyError) as exc:
            raise ConfigError(f"--mask {path}: not a static-masks file ({exc}); build one with"
                              " irtrack-track --mask-from FRAMES_WITHOUT_WING") from None
        if not masks:
            raise ConfigError(f"--mask {path}: holds no camera mask; build one with"
                              " irtrack-track --mask-from FRAMES_WITHOUT_WING")
        return StaticMasks(masks)

    def check(self, sizes: dict) -> None:
        """ConfigError unless every camera of sizes (name -> (w, h)) has a mask that size."""
        for cam, (w, h) in sizes.items():
            m = self.masks.get(cam)
            if m is None or m.shape != (h, w):
                raise ConfigError(f"static masks have no {w}x{h} mask for camera '{cam}'"
                                  f" (they have {sorted(self.masks)}); rebuild them with"
                                  " --mask-from for this rig")

    def keep(self, camera: str, uv_px: np.ndarray) -> np.ndarray:
        """(n,) bool: the observations uv_px (n, 2) [px] outside the camera's mask."""
        m = self.masks.get(camera)
        if m is None or not len(uv_px):
            return np.ones(len(uv_px), bool)
        h, w = m.shape
        u = np.clip(np.rint(uv_px[:, 0]).astype(np.int64), 0, w - 1)
        v = np.clip(np.rint(uv_px[:, 1]).astype(np.int64), 0, h - 1)
        return ~m[v, u]

    def fraction(self) -> dict:
        """Per camera the masked share of its pixels."""
        return {cam: float(m.mean()) for cam, m in self.masks.items()}


def masks_path(calibration: str | Path) -> Path:
    """The masks file beside a calibration: <calibration stem>.masks.npz."""
    calibration = Path(calibration)
    return calibration.with_name(calibration.stem + ".masks.npz")


def masked(seen, masks: StaticMasks, names) -> SetObservations:
    """A set's observations (tracker_inputs.SetObservations) without those inside the
    static masks of their cameras (names in rig order)."""
    return seen.select([masks.keep(name, uv) for name, uv in zip(names, seen.uv_px,
                                                                  strict=True)])


def masks_for_run(mask_from, mask, calibration, sizes: dict, inputs=()) -> StaticMasks | None:
    """The static masks of an irtrack-track run: built from the frames folder mask_from
    and saved beside the calibration (masks_path), or loaded from the file mask, or None;
    checked against the cameras' sizes (name -> (w, h))."""
    if mask_from is not None and mask is not None:
        raise ConfigError("--mask-from and --mask: give one (--mask-from builds the masks,"
                          " --mask reuses a file it wrote)")
    if mask_from is None and mask is None:
        return None
    if mask is not None:
        masks = StaticMasks.load(mask)
    else:
        from irtrack.records.file_safety import check_output

        out = check_output(masks_path(calibration), "static masks (beside --calibration)",
                           inputs)
        masks = StaticMasks.build(mask_from, list(sizes))
        masks.check(sizes)
        masks.save(out)
        return masks
    masks.check(sizes)
    return masks
