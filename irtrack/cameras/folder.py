"""A dataset camera folder `<dataset>/<camera>/<frame>.png` played as a camera (dry runs).

Device: the camera folder's path. Free run delivers a frame every 1 / frame_rate_hz
seconds (host clock); trigger = "software" one frame per trigger(). The folder's frames
play in frame order, once. Counter = frames delivered; camera time = frame index /
frame_rate_hz (the dataset's nominal exposure time).
"""

from __future__ import annotations

from pathlib import Path

from irtrack.cameras.backend import Camera, CameraSettings, DeviceInfo, Grab, Pacer, now_s
from irtrack.io.framesource import FrameSource
from irtrack.records.errors import ConfigError, FrameError


def devices() -> list[DeviceInfo]:
    """Folders are not discovered: none listed (give their path in the rig file)."""
    return []


class FolderCamera(Camera):
    """One camera folder of a dataset, played at a set rate."""

    backend = "folder"

    def __init__(self, name: str, device: str):
        super().__init__(name, device)
        self._source: FrameSource | None = None
        self._frames: list[int] = []
        self._next = 0
        self._pace = Pacer()

    def open(self) -> None:
        folder = Path(self.device)
        if not folder.is_dir():
            raise ConfigError(f"{self.where()}: no such folder; give the path of a dataset"
                              " camera folder <dataset>/<camera>")
        self._source = FrameSource(folder.parent)
        if folder.name not in self._source.cameras:
            raise ConfigError(f"{self.where()}: no <frame>.png files in {folder}")
        self._frames = [f for f in self._source.frames if self._has(f, folder.name)]

    def _has(self, frame: int, camera: str) -> bool:
        try:
            self._source.file(frame, camera)
            return True
        except FrameError:
            return False

    def configure(self, settings: CameraSettings) -> None:
        s = settings
        for key in ("exposure_us", "gain_db", "roi"):
            if getattr(s, key) is not None:
                raise self.refuse(key, getattr(s, key), "a recorded folder cannot change it")
        if s.ptp or s.extra:
            raise self.refuse("ptp" if s.ptp else next(iter(s.extra)), True,
                              "not a setting of the folder backend")
        if s.trigger not in ("free", "software"):
            raise self.refuse("trigger", s.trigger, "a folder plays free-run or on software"
                              " trigger only")
        image = self.read(0)
        fmt = "Mono8" if image.dtype.itemsize == 1 else "Mono16"
        if s.pixel_format is not None and s.pixel_format[:5] == "Mono8" and fmt != "Mono8":
            raise self.refuse("pixel_format", s.pixel_format, f"the folder's frames are {fmt}")
        self.settings = settings
        self.size_px = (int(image.shape[1]), int(image.shape[0]))

    def read(self, k: int):
        """(h, w) image of the k-th frame of the folder (cycling)."""
        return self._source.read(self._frames[k % len(self._frames)], Path(self.device).name)

    @property
    def period_s(self) -> float:
        return 1.0 / (self.settings.frame_rate_hz or 250.0)

    def start(self) -> None:
        self.finished = False
        self._next = 0
        self._pace.start(1.0 / self.period_s)

    def trigger(self) -> None:
        if self.settings.trigger != "software":
            raise self.refuse("trigger", "software", "the rig file sets free run")
        self._pace.trigger()

    def grab(self, timeout_s: float = 1.0) -> Grab | None:
        if self._next >= len(self._frames):
            self.finished = True
            return None
        if not self._pace.ready(self._next, self.settings.trigger == "software", timeout_s):
            return None
        k = self._next
        self._next += 1
        frame = self._frames[k]
        return Grab(self.read(k), k, int(round(frame * self.period_s * 1e9)), now_s(), frame)

    def stop(self) -> None:
        pass

    def close(self) -> None:
        self._source = None
