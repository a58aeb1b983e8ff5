"""Basler cameras through pypylon (extra irtrack[pylon]); its camera emulator included.

pypylon is imported when a pylon camera is first used, so the rest of irtrack runs without
it. `PYLON_CAMEMU=N` makes the pylon runtime show N emulated cameras (serials "0815-0000",
...); CameraSettings.extra = {"image_folder": DIR} makes one play DIR's images in name order
(ImageFileMode On, TestImageSelector Off), cycling.

Node names follow SFNC (ExposureTime, Gain, AcquisitionFrameRate) with the older GigE names
(ExposureTimeAbs, GainRaw-less GainAbs, AcquisitionFrameRateAbs) as fallbacks.
"""

from __future__ import annotations

from irtrack.cameras.backend import BackendMissing, Camera, CameraSettings, DeviceInfo, Grab, now_s
from irtrack.records.errors import ConfigError

_LINES = {"line1": "Line1", "line2": "Line2", "line3": "Line3", "line4": "Line4"}
ACTION_KEYS = (0x4952_5452, 0x1, 0xFFFF_FFFF)  # device key, group key, group mask ("IRTR")


def _pylon():
    try:
        from pypylon import genicam, pylon
    except ImportError as exc:
        raise BackendMissing("the pylon backend needs pypylon: pip install 'irtrack[pylon]'"
                             f" ({exc})") from None
    return pylon, genicam


def devices() -> list[DeviceInfo]:
    """Every pylon device (emulated ones included) the runtime sees."""
    pylon, _ = _pylon()
    return [DeviceInfo("pylon", d.GetModelName(), d.GetSerialNumber())
            for d in pylon.TlFactory.GetInstance().EnumerateDevices()]


class PylonCamera(Camera):
    """A Basler camera by serial number (device)."""

    backend = "pylon"

    def __init__(self, name: str, device: str):
        super().__init__(name, device)
        self._cam = None
        self._software = False

    def open(self) -> None:
        pylon, genicam = _pylon()
        tl = pylon.TlFactory.GetInstance()
        found = [d for d in tl.EnumerateDevices() if d.GetSerialNumber() == self.device]
        if not found:
            seen = [d.GetSerialNumber() for d in tl.EnumerateDevices()]
            raise ConfigError(f"{self.where()}: no pylon device with serial {self.device}"
                              f" (seen: {', '.join(seen) or 'none'}); check the cable and the"
                              " serial in the rig file (irtrack-cameras list)")
        try:
            self._cam = pylon.InstantCamera(tl.CreateDevice(found[0]))
            self._cam.Open()
        except genicam.GenericException as exc:
            raise ConfigError(f"{self.where()}: cannot open ({exc.GetDescription()}); is"
                              " another program using it?") from None

    def _node(self, names: tuple[str, ...]):
        _, genicam = _pylon()
        nodemap = self._cam.GetNodeMap()
        for name in names:
            node = nodemap.GetNode(name)
            if node is not None and genicam.IsAvailable(node):
                return name, node
        return None, None

    def _set(self, setting: str, names: tuple[str, ...], value) -> None:
        _, genicam = _pylon()
        name, node = self._node(names)
        if node is None or not genicam.IsWritable(node):
            raise self.refuse(setting, value, f"the camera has no writable {'/'.join(names)}")
        try:
            node.SetValue(value)
        except genicam.GenericException as exc:
            raise self.refuse(setting, value, exc.GetDescription().split(" : ")[0]) from None

    def configure(self, settings: CameraSettings) -> None:
        s = settings
        extra = dict(s.extra)
        folder = extra.pop("image_folder", None)
        if extra:
            raise self.refuse(next(iter(extra)), extra[next(iter(extra))],
                              "not a setting of the pylon backend (known: image_folder)")
        if s.pixel_format is not None:
            self._set("pixel_format", ("PixelFormat",), s.pixel_format)
        if s.roi is not None:
            x, y, w, h = (int(v) for v in s.roi)
            self._set("roi", ("OffsetX",), 0)
            self._set("roi", ("OffsetY",), 0)
            self._set("roi", ("Width",), w)
            self._set("roi", ("Height",), h)
            self._set("roi", ("OffsetX",), x)
            self._set("roi", ("OffsetY",), y)
        if s.exposure_us is not None:
            self._set("exposure_us", ("ExposureTime", "ExposureTimeAbs"), float(s.exposure_us))
        if s.gain_db is not None:
            self._set("gain_db", ("Gain", "GainAbs"), float(s.gain_db))
        if s.frame_rate_hz is not None and s.trigger == "free":
            name, _ = self._node(("AcquisitionFrameRateEnable",))
            if name:
                self._set("frame_rate_hz", (name,), True)
            self._set("frame_rate_hz", ("AcquisitionFrameRate", "AcquisitionFrameRateAbs"),
                      float(s.frame_rate_hz))
        self._set("trigger", ("TriggerSelector",), "FrameStart")
        if s.trigger == "free":
            self._set("trigger", ("TriggerMode",), "Off")
        else:
            source = {"software": "Software", "action": "Action1"}.get(s.trigger,
                                                                       _LINES.get(s.trigger))
            self._set("trigger", ("TriggerMode",), "On")
            self._set("trigger", ("TriggerSource",), source)
        if s.trigger == "action":
            for node, value in zip(("ActionDeviceKey", "ActionGroupKey", "ActionGroupMask"),
                                   ACTION_KEYS, strict=True):
                self._set("trigger", (node,), value)
        if s.ptp:
            self._set("ptp", ("PtpEnable", "GevIEEE1588"), True)
        if folder is not None:
            self._set("image_folder", ("ImageFileMode",), "On")
            self._set("image_folder", ("TestImageSelector",), "Off")
            self._set("image_folder", ("ImageFilename",), str(folder))
        self._software = s.trigger == "software"
        self.shared_trigger = s.trigger == "action"  # one action command triggers them all
        self.settings = settings
        self.size_px = (int(self._cam.Width.Value), int(self._cam.Height.Value))

    def start(self) -> None:
        pylon, _ = _pylon()
        self._cam.StartGrabbing(pylon.GrabStrategy_OneByOne)

    def trigger(self) -> None:
        pylon, _ = _pylon()
        if self.shared_trigger:  # broadcast to every camera of the group
            tl = pylon.TlFactory.GetInstance().CreateTl("BaslerGigE")
            tl.ActionCommand(*ACTION_KEYS).IssueNoWait()
            return
        if not self._software:
            raise self.refuse("trigger", "software", "the rig file sets another trigger")
        self._cam.WaitForFrameTriggerReady(5000, pylon.TimeoutHandling_ThrowException)
        self._cam.ExecuteSoftwareTrigger()

    def grab(self, timeout_s: float = 1.0) -> Grab | None:
        pylon, genicam = _pylon()
        try:
            result = self._cam.RetrieveResult(int(timeout_s * 1000), pylon.TimeoutHandling_Return)
        except genicam.GenericException as exc:
            raise ConfigError(f"{self.where()}: grab failed ({exc.GetDescription()})") from None
        if result is None or not result.IsValid():
            return None
        try:
            host = now_s()
            if not result.GrabSucceeded():  # an incomplete frame: the sync counts it missing
                return None
            image = result.GetArray().copy()
            stamp = int(result.TimeStamp)  # the emulator's are 0: none
            return Grab(image, int(result.BlockID), stamp if stamp else None, host)
        finally:
            result.Release()

    def stop(self) -> None:
        if self._cam is not None and self._cam.IsGrabbing():
            self._cam.StopGrabbing()

    def close(self) -> None:
        if self._cam is not None:
            self.stop()
            self._cam.Close()
            self._cam = None
