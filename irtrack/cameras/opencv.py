"""UVC devices and video files through cv2.VideoCapture.

Device: an index ("0") for a UVC camera, or a video file's path. Frames come as grey
(h, w) uint8 (colour converted with cv2.COLOR_BGR2GRAY; a lossless grey video such as
FFV1 gives its frames back exactly). A video file plays free-run at frame_rate_hz (default
its own rate) or one frame per software trigger; counter = the frame's index, camera time =
the file's timestamp. UVC: free run only, no camera timestamp. Exposure, gain and frame rate
go to the device (CAP_PROP_*) and are refused by name where it does not take them; ROI is
cut on the host.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from irtrack.cameras.backend import Camera, CameraSettings, DeviceInfo, Grab, Pacer, now_s
from irtrack.records.errors import ConfigError

MAX_INDEX = 8  # UVC indices probed by `devices`


def devices() -> list[DeviceInfo]:
    """UVC devices that open at indices 0..MAX_INDEX-1 (/dev/video*)."""
    found = []
    for i in range(MAX_INDEX):
        if not Path(f"/dev/video{i}").exists():
            continue
        cap = cv2.VideoCapture(i)
        if cap.isOpened():
            found.append(DeviceInfo("opencv", cap.getBackendName(), str(i)))
        cap.release()
    return found


class OpenCVCamera(Camera):
    """A UVC camera (device = index) or a video file (device = path)."""

    backend = "opencv"

    def __init__(self, name: str, device: str):
        super().__init__(name, device)
        self._cap = None
        self._file = not str(device).isdigit()
        self._pace = Pacer()
        self._k = 0
        self._rate = 30.0

    def open(self) -> None:
        if self._file and not Path(self.device).is_file():
            raise ConfigError(f"{self.where()}: no such video file; check path in the rig file")
        self._cap = cv2.VideoCapture(self.device if self._file else int(self.device))
        if not self._cap.isOpened():
            raise ConfigError(f"{self.where()}: OpenCV cannot open it (not a video it can"
                              " decode, or no such device)")

    def _prop(self, setting: str, prop: int, value: float) -> None:
        if self._file or not self._cap.set(prop, float(value)):
            raise self.refuse(setting, value, "the device does not take it through OpenCV"
                              if not self._file else "a video file cannot change it")

    def configure(self, settings: CameraSettings) -> None:
        s = settings
        if s.extra or s.ptp:
            raise self.refuse("ptp" if s.ptp else next(iter(s.extra)), True,
                              "not a setting of the opencv backend")
        if s.pixel_format not in (None, "Mono8"):
            raise self.refuse("pixel_format", s.pixel_format, "OpenCV delivers 8-bit frames")
        if s.trigger not in ("free", "software") or (s.trigger == "software" and not self._file):
            raise self.refuse("trigger", s.trigger, "OpenCV plays free-run (and video files"
                              " on software trigger)")
        if s.exposure_us is not None:
            self._prop("exposure_us", cv2.CAP_PROP_EXPOSURE, s.exposure_us)
        if s.gain_db is not None:
            self._prop("gain_db", cv2.CAP_PROP_GAIN, s.gain_db)
        own = self._cap.get(cv2.CAP_PROP_FPS)
        if s.frame_rate_hz is not None and not self._file:
            self._prop("frame_rate_hz", cv2.CAP_PROP_FPS, s.frame_rate_hz)
        self._rate = float(s.frame_rate_hz or (own if own > 0 else 30.0))
        w = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if s.roi is not None:
            x, y, rw, rh = s.roi
            if x + rw > w or y + rh > h:
                raise self.refuse("roi", list(s.roi), f"outside the {w} x {h} px frame")
            w, h = rw, rh
        self.settings = settings
        self.size_px = (w, h)

    def start(self) -> None:
        self._k = 0
        self._pace.start(self._rate)

    def trigger(self) -> None:
        if self.settings.trigger != "software":
            raise self.refuse("trigger", "software", "the rig file sets free run")
        self._pace.trigger()

    def grab(self, timeout_s: float = 1.0) -> Grab | None:
        software = self.settings.trigger == "software"
        if (software or self._file) and not self._pace.ready(self._k, software, timeout_s):
            return None  # a file plays at the set rate (a device at its own)
        ok, image = self._cap.read()
        host = now_s()
        stamp_ms = self._cap.get(cv2.CAP_PROP_POS_MSEC) if self._file else None  # this frame's
        if not ok:
            self.finished = self._file
            return None
        if image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if self.settings.roi is not None:
            x, y, w, h = self.settings.roi
            image = np.ascontiguousarray(image[y:y + h, x:x + w])
        k = self._k
        self._k += 1
        stamp = int(round(stamp_ms * 1e6)) if stamp_ms is not None else None
        return Grab(image, k, stamp, host, k if self._file else None)

    def stop(self) -> None:
        pass

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
