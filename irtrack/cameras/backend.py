"""The one camera interface every backend implements, its records and the backend registry.

A Camera is opened, configured with CameraSettings, started, and grabbed from:

    cam = camera_class("pylon")(name="cam0", device="0815-0000")
    cam.open(); cam.configure(settings); cam.start()
    grab = cam.grab(timeout_s=1.0)      # Grab, or None on timeout
    cam.stop(); cam.close()

A setting the device refuses raises SettingRefused naming it; nothing is silently dropped.
"""

from __future__ import annotations

import importlib
import os
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from irtrack.records.errors import ConfigError

PIXEL_FORMATS = ("Mono8", "Mono10", "Mono12", "Mono16")  # 10..16 bit delivered as uint16
TRIGGERS = ("free", "software", "line1", "line2", "line3", "line4", "action")
BACKENDS = {"pylon": "irtrack.cameras.pylon:PylonCamera",
            "opencv": "irtrack.cameras.opencv:OpenCVCamera",
            "folder": "irtrack.cameras.folder:FolderCamera",
            "fake": "irtrack.cameras.fake:FakeCamera",
            # the hardware-in-the-loop plant's simulated cameras (irtrack.closedloop)
            "plant": "irtrack.closedloop.realtime.plant_cameras:PlantCamera"}


class SettingRefused(ConfigError):
    """A camera refused a setting (named in the message)."""


class BackendMissing(ConfigError):
    """A backend's library is not installed (the message names the extra to install)."""


@dataclass(frozen=True)
class Grab:
    """One frame as it reached the host.

    Attributes:
        image: (h, w) uint8 (Mono8) or uint16 (10..16 bit) grey frame.
        counter: the camera's frame counter as it reports it (the sync takes each camera's
            counts from its first frame).
        camera_time_ns: the camera's exposure timestamp [ns] on its own clock; None when it
            has none (the pylon emulator, UVC devices).
        host_time_s: host receive time, time.time() [s] (comparable across NTP/PTP hosts):
            when the frame was taken from the driver (with acquisition = "reader" a frame
            that waited in the driver while the reader tracked is stamped when taken).
        exposure: the exposure this frame shows where the source knows it (fake cameras and
            folders: the dataset frame index); None otherwise. Used to check the sync.
    """

    image: np.ndarray
    counter: int
    camera_time_ns: int | None
    host_time_s: float
    exposure: int | None = None
    slot: tuple | None = field(default=None, compare=False, repr=False)  # (camera, slot) of
    # a shared-memory ring (acquisition = "processes"): freed once the frame is used


@dataclass(frozen=True)
class DeviceInfo:
    """A device a backend sees: backend, model, serial (or index / path)."""

    backend: str
    model: str
    serial: str


@dataclass(frozen=True)
class CameraSettings:
    """Settings of one camera; None = leave the device's own value.

    Attributes:
        exposure_us: exposure time [us]. gain_db: analogue gain [dB].
        roi: (x, y, width, height) [px]. pixel_format: one of PIXEL_FORMATS.
        frame_rate_hz: free-run frame rate [Hz] (and the pace of software triggers).
        trigger: "free" (free run), "software", "line1".."line4" (hardware line, rising
            edge), "action" (action commands, GigE).
        ptp: PTP-synchronised camera clock (IEEE 1588) where the camera has it.
    """

    exposure_us: float | None = None
    gain_db: float | None = None
    roi: tuple[int, int, int, int] | None = None
    pixel_format: str | None = None
    frame_rate_hz: float | None = None
    trigger: str = "free"
    ptp: bool = False
    extra: dict = field(default_factory=dict)  # backend-specific nodes, e.g. emulator images

    def __post_init__(self):
        if self.pixel_format is not None and self.pixel_format not in PIXEL_FORMATS:
            raise ConfigError(f"pixel_format {self.pixel_format!r}: expected one of"
                              f" {', '.join(PIXEL_FORMATS)}")
        if self.trigger not in TRIGGERS:
            raise ConfigError(f"trigger {self.trigger!r}: expected one of {', '.join(TRIGGERS)}")
        for name in ("exposure_us", "frame_rate_hz"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ConfigError(f"{name} = {v!r}: expected a number > 0")
        if self.roi is not None and (len(self.roi) != 4 or min(self.roi[2:]) <= 0
                                     or min(self.roi[:2]) < 0):
            raise ConfigError(f"roi = {self.roi!r}: expected [x, y, width, height] with"
                              " x, y >= 0 and width, height > 0")


class Camera(ABC):
    """One camera of a backend. Args: name (the calibration's camera name), device
    (serial, index or path, as the backend reads it)."""

    backend = "?"
    shared_trigger = False  # True: one trigger() call triggers every camera (action commands)
    finished = False  # True once a recorded source (folder, video file) has played out
    host_clock_stamps = False  # True: camera_time_ns is mid-exposure on time.monotonic
    trigger_epoch_s: float | None = None  # host time [s] after which the rig's trigger runs
    # (set before start by LiveRig; cameras that model a trigger box, fake, count from it)

    def __init__(self, name: str, device: str):
        self.name = name
        self.device = str(device)
        self.settings = CameraSettings()
        self.size_px: tuple[int, int] | None = None  # (width, height) once configured

    def where(self) -> str:
        return f"camera {self.name} ({self.backend} {self.device})"

    def refuse(self, setting: str, value, reason: str) -> SettingRefused:
        """The error for a refused setting (raise it)."""
        return SettingRefused(f"{self.where()} refuses {setting} = {value!r}: {reason}; change"
                              f" or remove {setting} in the rig file")

    @abstractmethod
    def open(self) -> None:
        """Connect to the device (ConfigError naming it when it is not there)."""

    @abstractmethod
    def configure(self, settings: CameraSettings) -> None:
        """Apply every given setting, or raise SettingRefused naming the first refused one."""

    @abstractmethod
    def start(self) -> None:
        """Start acquisition (frames flow in free run, or on each trigger)."""

    @abstractmethod
    def grab(self, timeout_s: float = 1.0) -> Grab | None:
        """The next frame, or None when none came within timeout_s."""

    def trigger(self) -> None:
        """Issue one software trigger (trigger = "software")."""
        raise self.refuse("trigger", "software", "this backend has no software trigger")

    @abstractmethod
    def stop(self) -> None:
        """Stop acquisition."""

    @abstractmethod
    def close(self) -> None:
        """Release the device (safe to call twice)."""

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def camera_class(backend: str) -> type[Camera]:
    """The Camera class of a backend name; BackendMissing names the extra to install."""
    if backend not in BACKENDS:
        raise ConfigError(f"backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    module, cls = BACKENDS[backend].split(":")
    return getattr(importlib.import_module(module), cls)


def list_devices(backend: str) -> list[DeviceInfo]:
    """Devices that one backend sees (BackendMissing when its library is missing)."""
    module = importlib.import_module(BACKENDS[backend].split(":")[0])
    return module.devices()


def now_s() -> float:
    """Host receive time [s] (time.time: comparable across hosts on NTP/PTP)."""
    return time.time()


def raise_priority() -> str | None:
    """SCHED_FIFO 1 for the calling thread; None, or one line of why not (the caller goes on
    at normal priority)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (OSError, AttributeError) as exc:
        return (f"realtime priority refused ({getattr(exc, 'strerror', None) or exc});"
                " grabbing at normal priority")
    return None


def wait_until(t_s: float, timeout_s: float, clock=time.perf_counter) -> bool:
    """Sleep until clock() reaches t_s [s] and return True; False (after sleeping
    timeout_s) when that is further away than timeout_s."""
    wait = t_s - clock()
    if wait > timeout_s:
        if timeout_s > 0:
            time.sleep(timeout_s)
        return False
    if wait > 0:
        time.sleep(wait)
    return True


class Pacer:
    """The pace of a played source (folder, video file): software triggers counted, or free
    run at a rate from start().

        pacer.start(rate_hz); pacer.trigger()
        if pacer.ready(k, software, timeout_s): ...   # frame k may be given out now
    """

    def __init__(self):
        self.start(30.0)

    def start(self, rate_hz: float) -> None:
        self._triggers = threading.Semaphore(0)  # software triggers not yet served
        self._t0 = time.perf_counter()
        self.rate_hz = float(rate_hz)

    def trigger(self) -> None:
        self._triggers.release()

    def ready(self, k: int, software: bool, timeout_s: float) -> bool:
        """True once frame k is due (its trigger came, or its free-run time); False after
        timeout_s."""
        if software:
            return self._triggers.acquire(timeout=timeout_s)
        return wait_until(self._t0 + k / self.rate_hz, timeout_s)
