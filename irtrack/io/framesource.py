"""Dataset folders of frames, and detection CSV files.

Layout read by `FrameSource` (written by `irtrack-synth`, or recorded by a real rig):

    <dir>/<camera>/<frame>.png      one grey PNG (8 or 16 bit) per camera and frame

A camera folder is a sub-folder holding at least one `<integer>.png`; frame indices
are the integer file stems (zero padding optional). Other files are ignored. Every frame
of a camera has the size and bit depth of its first readable frame (FrameError
otherwise); unreadable frames are skipped, counted and warned about (the first, then
the 10th, 100th, ...).

Detection CSV (`write_detections_csv` / `read_detections_csv`): one row per blob,
columns `frame, camera, u_px, v_px, area_px, peak, flags, roundness`; u, v are
OpenCV pixels (centre of the top-left pixel = (0, 0)); flags are the
irtrack.records.detections FLAG_* bits.
"""

from __future__ import annotations

import csv
import io
import logging
import re
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from irtrack.detect.brightness import BrightnessCounter, format_report
from irtrack.io.files import Outputs
from irtrack.records.detections import Detections
from irtrack.records.errors import FrameError, IrtrackError
from irtrack.records.file_safety import atomic_write, load_toml, read_text

log = logging.getLogger(__name__)
# a corrupt PNG is reported once, by FrameError or a counted warning, not also by OpenCV's
# own multi-line log on stderr
cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)

CSV_COLUMNS = ("frame", "camera", "u_px", "v_px", "area_px", "peak", "flags", "roundness")
_FRAME_FILE = re.compile(r"^(\d+)\.png$", re.IGNORECASE)


class UnreadableFrameWarning(UserWarning):
    """A frame file could not be decoded; the run skipped it (counted)."""


def _worth_warning(n: int) -> bool:
    """Warn about the 1st, 10th, 100th, ... skipped file, not every one."""
    return n == 1 or (n % 10 == 0 and str(n).rstrip("0") == "1")


def image_format(image: np.ndarray) -> str:
    """'W x H px, B-bit' of a grey frame."""
    h, w = image.shape[:2]
    return f"{w} x {h} px, {8 * image.dtype.itemsize}-bit"


def read_png(path: str | Path) -> np.ndarray:
    """One grey frame from a PNG file -> (h, w) uint8 or uint16.

    Colour PNGs are converted to grey (cv2.COLOR_BGR2GRAY).
    Raises FrameError naming the file when it is missing, empty or not a decodable PNG.
    """
    path = Path(path)
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise FrameError(f"{path}: cannot read the file ({exc.strerror})") from exc
    if data.size == 0:
        raise FrameError(f"{path}: empty file; re-export or delete this frame")
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FrameError(f"{path}: not a decodable PNG (corrupt or truncated); re-export or"
                         " delete this frame")
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype not in (np.uint8, np.uint16):
        raise FrameError(f"{path}: pixel type {image.dtype}; expected 8- or 16-bit grey")
    return image


class FrameFormatError(FrameError):
    """A frame whose size or bit depth differs from the other frames of its camera."""


@dataclass
class FrameSource:
    """A dataset folder `<path>/<camera>/<frame>.png`.

    Attributes:
        path: the folder.
        cameras: camera folder names, sorted.
        frames: sorted frame indices present for at least one camera.
        unreadable: paths of frame files skipped so far as unreadable (by iteration).
    """

    path: Path
    cameras: list[str] = field(init=False)
    frames: list[int] = field(init=False)
    unreadable: list[Path] = field(init=False, default_factory=list)

    def __post_init__(self):
        self.path = Path(self.path)
        if not self.path.is_dir():
            raise FrameError(f"{self.path}: no such folder; expected a dataset folder"
                             " <dir>/<camera>/<frame>.png (e.g. written by irtrack-synth)")
        self._files: dict[str, dict[int, Path]] = {}
        for sub in sorted(p for p in self.path.iterdir() if p.is_dir()):
            files = {}
            for f in sub.iterdir():
                m = _FRAME_FILE.match(f.name)
                if m and f.is_file():
                    files[int(m.group(1))] = f
            if files:
                self._files[sub.name] = files
        if not self._files:
            raise FrameError(f"{self.path}: no camera folders with <frame>.png files; expected"
                             " <dir>/<camera>/<frame>.png (e.g. cam0/000000.png)")
        self.cameras = sorted(self._files)
        self.frames = sorted(set().union(*(set(f) for f in self._files.values())))
        self._format: dict[str, tuple[tuple, np.dtype, Path]] = {}  # first frame per camera

    def file(self, frame: int, camera: str) -> Path:
        """Path of one frame file; FrameError when the camera or frame is absent."""
        if camera not in self._files:
            raise FrameError(f"{self.path}: no camera '{camera}'; cameras: {self.cameras}")
        try:
            return self._files[camera][int(frame)]
        except KeyError:
            raise FrameError(f"{self.path}/{camera}: no frame {frame}") from None

    def read(self, frame: int, camera: str) -> np.ndarray:
        """(h, w) uint8/uint16 image of one camera and frame; FrameError names the file,
        also when its size or bit depth differs from the camera's first frame read."""
        path = self.file(frame, camera)
        return self._checked(camera, path, read_png(path))

    def _checked(self, camera: str, path: Path, image: np.ndarray) -> np.ndarray:
        first = self._format.setdefault(camera, (image.shape, image.dtype, path))
        if (image.shape, image.dtype) != first[:2]:
            raise FrameFormatError(
                f"{path} is {image_format(image)} but {first[2].name} of the same camera is"
                f" {image_format(np.empty(first[0], first[1]))}: a camera folder holds one"
                f" image size and bit depth; move the odd frames out of {path.parent}")
        return image

    def image_size_px(self, camera: str) -> tuple[int, int] | None:
        """(width, height) of the camera's frames (from its first readable one), or None
        when none of them can be read."""
        if camera not in self._format:
            for frame in sorted(self._files[camera]):
                try:
                    self.read(frame, camera)
                    break
                except FrameFormatError:
                    raise
                except FrameError:
                    continue
        if camera not in self._format:
            return None
        h, w = self._format[camera][0][:2]
        return int(w), int(h)

    def check_sizes(self, sizes_px: dict[str, tuple[int, int]], where: str) -> None:
        """FrameError unless every camera's frames have the size `sizes_px` gives it (the
        calibration's, named by `where`)."""
        for camera, size in sizes_px.items():
            if camera not in self._files:
                continue
            found = self.image_size_px(camera)
            if found is not None and tuple(found) != tuple(size):
                raise FrameError(
                    f"frames of {camera} ({self.path / camera}) are {found[0]} x {found[1]} px"
                    f" but {where} has {camera} at {size[0]} x {size[1]} px: pass the"
                    " calibration of these cameras, or recalibrate at this resolution")

    def read_set(self, frame: int, skip_unreadable: bool = True) -> dict[str, np.ndarray]:
        """Images of every camera that has this frame: {camera: image}.

        With skip_unreadable, a missing or corrupt file is left out of the dict, added
        to `unreadable` and reported by an UnreadableFrameWarning; else FrameError.
        """
        images = {}
        for cam in self.cameras:
            path = self._files[cam].get(int(frame))
            if path is None:
                continue
            try:
                images[cam] = self._checked(cam, path, read_png(path))
            except FrameFormatError:
                raise
            except FrameError as exc:
                if not skip_unreadable:
                    raise
                self.unreadable.append(path)
                if _worth_warning(len(self.unreadable)):
                    warnings.warn(f"skipped ({len(self.unreadable)} so far): {exc}",
                                  UnreadableFrameWarning, stacklevel=2)
        return images

    def __iter__(self) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        """(frame, {camera: image}) for every frame, unreadable files skipped and counted."""
        for frame in self.frames:
            yield frame, self.read_set(frame)

    def __len__(self) -> int:
        return len(self.frames)


# ---------------------------------------------------------------- detection over a folder
@dataclass
class DetectionRun:
    """What `detect_folder` did: counts for the log line, and brightness advice.

    Attributes:
        n_frames: frame indices processed; n_images: images detected;
        n_blobs: blobs written; skipped: (path, reason) of images skipped;
        brightness: per-camera saturated / merged counts (irtrack.detect.brightness);
            `brightness_text()` gives one line of advice per camera.
    """

    n_frames: int = 0
    n_images: int = 0
    n_blobs: int = 0
    skipped: list[tuple[str, str]] = field(default_factory=list)
    brightness: BrightnessCounter = field(default_factory=BrightnessCounter)

    def brightness_text(self) -> str:
        """Per camera: blobs, saturated, merged -> advice (one line each)."""
        return format_report(self.brightness.report())


def detect_folder(source: FrameSource | str | Path, config=None,
                  run: DetectionRun | None = None) -> Iterator[tuple[int, Detections]]:
    """Detect blobs in every image of a dataset folder: yields (frame, Detections).

    Unreadable PNGs and frames the detector refuses (over-exposed, wrong type) are
    skipped with a counted UnreadableFrameWarning naming the file; the run goes on.
    Pass a DetectionRun to collect the counts.
    """
    from irtrack.detect.full_frame import detect_image

    source = source if isinstance(source, FrameSource) else FrameSource(source)
    run = run if run is not None else DetectionRun()
    for frame in source.frames:
        run.n_frames += 1
        for cam in source.cameras:
            try:
                path = source.file(frame, cam)
            except FrameError:
                continue
            try:
                det = detect_image(source.read(frame, cam), cam, config)
            except FrameFormatError:
                raise
            except FrameError as exc:
                run.skipped.append((str(path), str(exc)))
                if _worth_warning(len(run.skipped)):
                    warnings.warn(f"skipped image {len(run.skipped)}: {exc}"
                                  + ("" if str(path) in str(exc) else f" ({path})"),
                                  UnreadableFrameWarning, stacklevel=2)
                continue
            run.n_images += 1
            run.n_blobs += len(det)
            run.brightness.add(det)
            yield frame, det


# ---------------------------------------------------------------- CSV
def write_detections_csv(path: str | Path, rows: Iterable[tuple[int, Detections]],
                         outputs: Outputs | None = None) -> int:
    """Write (frame, Detections) pairs as one CSV row per blob (atomic); returns rows written.

    Columns: frame, camera, u_px, v_px, area_px, peak, flags, roundness (CSV_COLUMNS);
    coordinates with 6 decimals [px].
    """
    n = 0

    def write(tmp):
        nonlocal n
        with open(tmp, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(CSV_COLUMNS)
            for frame, det in rows:
                for (u, v), area, peak, flags, rnd in zip(det.uv_px, det.area_px, det.peak,
                                                          det.flags, det.roundness, strict=True):
                    writer.writerow((int(frame), det.camera, f"{u:.6f}", f"{v:.6f}",
                                     f"{area:.1f}", f"{peak:.2f}", int(flags), f"{rnd:.4f}"))
                    n += 1
    if outputs is None:
        atomic_write(path, write, "detections CSV")
    else:
        outputs.write(path, write, "detections CSV")
    return n


def read_detections_csv(path: str | Path) -> dict[tuple[int, str], Detections]:
    """Read a detection CSV -> {(frame, camera): Detections}, in file order.

    Missing roundness column -> NaN. FrameError names the file and line of a bad row.
    """
    path = Path(path)
    out: dict[tuple[int, str], list] = {}
    content = read_text(path, "detections CSV", FrameError,
                        "write one with irtrack-track --detections-out")
    with io.StringIO(content, newline="") as fh:
        reader = csv.DictReader(fh)
        need = set(CSV_COLUMNS) - {"roundness"}
        if reader.fieldnames is None or not need <= set(reader.fieldnames):
            raise FrameError(f"{path}: expected columns {list(CSV_COLUMNS)}, found"
                             f" {reader.fieldnames}; pass a CSV of irtrack-track"
                             " --detections-out")
        for line, row in enumerate(reader, start=2):
            try:
                key = (int(float(row["frame"])), row["camera"])
                rnd = row.get("roundness")
                out.setdefault(key, []).append((
                    float(row["u_px"]), float(row["v_px"]), float(row["area_px"]),
                    float(row["peak"]), int(row["flags"]),
                    float(rnd) if rnd not in (None, "") else np.nan))
            except (TypeError, ValueError, OverflowError) as exc:
                raise FrameError(f"{path}:{line}: bad detection row {row} ({exc}); correct"
                                 " or delete that row") from exc
    result = {}
    for (frame, cam), items in out.items():
        a = np.array(items, dtype=np.float64).reshape(-1, 6)
        result[(frame, cam)] = Detections(cam, a[:, :2], a[:, 2], a[:, 3], a[:, 5],
                                          a[:, 4].astype(np.uint8))
    return result


MAX_FPS = 100_000.0  # frame rates above this are a typo, not a camera


def dataset_fps(frames_dir: Path) -> float | None:
    """The frame rate in <frames_dir>/dataset.toml, or None when it is missing, unreadable or
    out of range (0 < fps <= MAX_FPS)."""
    meta = frames_dir / "dataset.toml"
    if not meta.is_file():
        return None
    try:
        fps = float(load_toml(meta, "dataset file")["dataset"]["fps"])
    except (IrtrackError, KeyError, TypeError, ValueError):
        return None
    return fps if np.isfinite(fps) and 0 < fps <= MAX_FPS else None
