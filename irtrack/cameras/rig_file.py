"""The rig file `cameras.toml`: each calibration camera name -> a device and its settings.

    [rig]
    frame_rate_hz = 250.0     # trigger / frame rate [Hz]; time_s = frame set / frame_rate_hz
    sync = "counter"          # frame sets by "counter" (trigger count) or "timestamp"
    tolerance = 0.25          # timestamp sync: frames within tolerance x period of the set
    max_wait_s = 1.0          # a set still missing a view after this is given up [s]
    queue = 8                 # frames buffered per camera; beyond, the oldest is dropped
    acquisition = "auto"      # "reader": the reader grabs between sets (one trigger, counter
                              # sync only); "threads": a grab thread per trigger group;
                              # "processes": a grab process per camera, frames in shared
                              # memory (irtrack.cameras.shm); "auto": reader where it can

    [cameras.cam0]
    backend = "pylon"         # pylon | opencv | folder | fake
    serial = "0815-0000"      # pylon: serial; opencv: index = 0 or path = "v.mkv";
                              # folder / fake: path = "DATASET/cam0";
                              # plant: path = "sim" or "udp://HOST:PORT"
    trigger = "software"      # free | software | line1..line4 | action
    pixel_format = "Mono8"    # Mono8 | Mono10 | Mono12 | Mono16 (10..16 bit as uint16)
    roi = [0, 0, 2048, 2048]  # x, y, width, height [px]
    exposure_us = 1000.0
    gain_db = 0.0
    ptp = false
    [cameras.cam0.extra]      # backend-specific, e.g. the emulator's image_folder

Every key is checked: an unknown one is refused by name (ConfigError).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import tomli_w

from irtrack.cameras.backend import BACKENDS, CameraSettings
from irtrack.records.errors import ConfigError
from irtrack.records.file_safety import atomic_write, load_toml

ACQUISITIONS = ("threads", "reader", "processes")
RIG_KEYS = {"frame_rate_hz", "sync", "tolerance", "max_wait_s", "queue", "acquisition"}
DEVICE_KEYS = ("serial", "index", "path")
FILE_BACKENDS = ("opencv", "folder", "fake")  # their path is a file, relative to the rig file
SETTING_KEYS = {"trigger", "pixel_format", "roi", "exposure_us", "gain_db", "frame_rate_hz",
                "ptp", "extra"}


@dataclass(frozen=True)
class CameraEntry:
    """One camera of the rig file: its calibration name, backend, device and settings."""

    name: str
    backend: str
    device: str
    settings: CameraSettings
    device_key: str = "serial"


@dataclass(frozen=True)
class RigFile:
    """A parsed cameras.toml (see the module docstring for the keys)."""

    cameras: list[CameraEntry]
    frame_rate_hz: float = 250.0
    sync: str = "counter"
    tolerance: float = 0.25
    max_wait_s: float = 1.0
    queue: int = 8
    acquisition: str = "auto"
    path: Path | None = field(default=None, compare=False)

    def __post_init__(self):
        if not self.cameras:
            raise ConfigError(f"rig file {self.path}: no [cameras.NAME] section; add one per"
                              " camera (irtrack-cameras rig --emulate writes an example)")
        if self.sync not in ("counter", "timestamp"):
            raise ConfigError(f"rig file {self.path}: sync = {self.sync!r}; expected"
                              " 'counter' or 'timestamp'")
        if not (0 < self.frame_rate_hz <= 100_000):
            raise ConfigError(f"rig file {self.path}: frame_rate_hz = {self.frame_rate_hz};"
                              " expected 0 < rate <= 100000 Hz")
        if not (0 < self.tolerance < 0.5):
            raise ConfigError(f"rig file {self.path}: tolerance = {self.tolerance}; expected"
                              " a fraction of the frame period in (0, 0.5)")
        if self.acquisition not in ("auto", *ACQUISITIONS):
            raise ConfigError(f"rig file {self.path}: acquisition = {self.acquisition!r};"
                              " expected 'auto', 'threads', 'reader' or 'processes'")
        if self.acquisition == "reader" and not self.one_trigger:
            triggers = {c.settings.trigger for c in self.cameras}
            raise ConfigError(f"rig file {self.path}: acquisition = 'reader' needs sync ="
                              " 'counter' and every camera on one trigger (software, one line"
                              f" or action; found sync = {self.sync!r}, trigger"
                              f" {', '.join(sorted(triggers))}); set acquisition = 'threads'")
        if not (self.max_wait_s > 0 and int(self.queue) == self.queue and self.queue >= 1):
            raise ConfigError(f"rig file {self.path}: max_wait_s must be > 0 and queue an"
                              " integer >= 1")

    @property
    def one_trigger(self) -> bool:
        """Frame sets by trigger count and every camera on one trigger (or a single camera):
        the reader can grab them all itself."""
        triggers = {c.settings.trigger for c in self.cameras}
        return self.sync == "counter" and len(triggers) == 1 and (
            triggers != {"free"} or len(self.cameras) == 1)

    @property
    def acquisition_mode(self) -> str:
        """The acquisition used: "auto" is "reader" for a rig on one trigger with counter
        sync (`one_trigger`), else "threads"."""
        if self.acquisition != "auto":
            return self.acquisition
        return "reader" if self.one_trigger else "threads"

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def camera(self, name: str) -> CameraEntry:
        for c in self.cameras:
            if c.name == name:
                return c
        raise ConfigError(f"rig file {self.path}: no camera {name!r}; cameras:"
                          f" {', '.join(self.names)}")

    @classmethod
    def load(cls, path: str | Path) -> RigFile:
        """Read and check a cameras.toml (ConfigError naming the file and key)."""
        path = Path(path)
        doc = load_toml(path, "rig file", ConfigError)
        unknown = set(doc) - {"rig", "cameras"}
        if unknown:
            raise ConfigError(f"rig file {path}: unknown section(s) {sorted(unknown)}; expected"
                              " [rig] and [cameras.NAME]")
        rig = doc.get("rig", {})
        bad = set(rig) - RIG_KEYS
        if bad:
            raise ConfigError(f"rig file {path}: unknown [rig] key(s) {sorted(bad)}; known:"
                              f" {sorted(RIG_KEYS)}")
        cameras = [_entry(path, name, table) for name, table in doc.get("cameras", {}).items()]
        try:
            return cls(cameras, path=path, **rig)
        except TypeError as exc:
            raise ConfigError(f"rig file {path}: bad [rig] value ({exc})") from None

    def save(self, path: str | Path) -> None:
        """Write the rig file atomically (an old one kept as .bak)."""
        doc = {"rig": {"frame_rate_hz": self.frame_rate_hz, "sync": self.sync,
                       "tolerance": self.tolerance, "max_wait_s": self.max_wait_s,
                       "queue": self.queue, "acquisition": self.acquisition}, "cameras": {}}
        for c in self.cameras:
            s = c.settings
            t = {"backend": c.backend,
                 c.device_key: int(c.device) if c.device_key == "index" else c.device,
                 "trigger": s.trigger}
            for key in ("pixel_format", "exposure_us", "gain_db", "frame_rate_hz"):
                if getattr(s, key) is not None:
                    t[key] = getattr(s, key)
            if s.roi is not None:
                t["roi"] = list(s.roi)
            if s.ptp:
                t["ptp"] = True
            if s.extra:
                t["extra"] = dict(s.extra)
            doc["cameras"][c.name] = t
        atomic_write(path, lambda tmp: tmp.write_bytes(tomli_w.dumps(doc).encode()), "rig file")


def _entry(path: Path, name: str, table) -> CameraEntry:
    where = f"rig file {path}: [cameras.{name}]"
    if not isinstance(table, dict):
        raise ConfigError(f"{where} is not a table; write [cameras.{name}] with backend = ...")
    bad = set(table) - SETTING_KEYS - set(DEVICE_KEYS) - {"backend"}
    if bad:
        raise ConfigError(f"{where}: unknown key(s) {sorted(bad)}; known: backend,"
                          f" {', '.join(DEVICE_KEYS)}, {', '.join(sorted(SETTING_KEYS))}")
    backend = table.get("backend")
    if backend not in BACKENDS:
        raise ConfigError(f"{where}: backend = {backend!r}; expected one of"
                          f" {', '.join(BACKENDS)}")
    given = [k for k in DEVICE_KEYS if k in table]
    if len(given) != 1:
        raise ConfigError(f"{where}: give exactly one of serial, index or path (found"
                          f" {given or 'none'})")
    device = str(table[given[0]])
    if given[0] == "path" and backend in FILE_BACKENDS and not Path(device).is_absolute():
        device = str((path.parent / device).resolve())
    kw = {k: table[k] for k in SETTING_KEYS if k in table}
    folder = kw.get("extra", {}).get("image_folder") if isinstance(kw.get("extra"), dict) else None
    if folder is not None and not Path(folder).is_absolute():
        kw["extra"] = {**kw["extra"], "image_folder": str((path.parent / folder).resolve())}
    if "roi" in kw:
        kw["roi"] = tuple(kw["roi"])
    try:
        settings = CameraSettings(**kw)
    except (ConfigError, TypeError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return CameraEntry(name, backend, device, settings, given[0])
