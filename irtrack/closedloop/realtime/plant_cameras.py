"""Camera backend "plant": the hardware-in-the-loop plant's cameras, so that a loop closed on
live cameras (`irtrack-run --sensor cameras`) can be run and tested without hardware.

    [cameras.cam0]
    backend = "plant"
    path = "sim"                 # the plant: "sim" (servo link 'sim' of this process) or
                                 # "udp://HOST:PORT" (servo lines received on that port)
    trigger = "line1"            # the plant's cameras are triggered together, as by a box;
                                 # "software": host-paced, see below
    [cameras.cam0.extra]
    mode = "object"              # object-mode tiles (default) or "grayscale" whole frames
    bump_deg = 0.5               # the camera knocked: turned by this angle [deg] about
    bump_axis = [0.3, 1.0, 0.2]  # this axis (camera frame) from bump_at_s [s] of the
    bump_at_s = 1.0              # plant's time on (default no bump)

Every camera of one plant shares a PlantFeed: a thread that runs the hil.HilPlant against
the wall clock, as `irtrack-serve --plant` does (the servo lines drive the plant; each frame
is rendered at its exposure midpoint once the exposure has ended) and hands every camera its
view. The feed renders for all cameras at once; when it falls behind the frame rate it
renders the newest exposed frame, and the frames it skipped are lost on the cameras' links:
their counters skip them and the sync counts them as drops. The camera timestamp is the
exposure midpoint on this host's time.monotonic clock (`host_clock_stamps`). The plant's
true z of every rendered frame is kept (`PlantFeed.truth`) so that a test can measure the
vision error; it never reaches the tracker.

With trigger = "software" (every camera of the plant) the plant is host-paced instead: frame
f is rendered once the reader has triggered it on every camera, and the plant's time is f /
fps, not the wall clock, so no frame is lost however slow the host and the frames are the
same on every host (bumps happen at bump_at_s of that time). The camera timestamp is then
the host time the frame was rendered. A servo link cannot drive a host-paced plant (its
lines arrive on the wall clock): the loop (`irtrack-run --sensor cameras`) needs "line1".
"""

from __future__ import annotations

import threading
from collections import deque

import numpy as np

from irtrack.cameras.backend import Camera, CameraSettings, Grab, now_s
from irtrack.closedloop.realtime.hil import HilPlant, InProcessServoSender
from irtrack.links.servo_link import UdpServoListener
from irtrack.records.errors import ConfigError
from synthetic_data.wing import led_normals_world, marker_positions_world

PLANT_KEYS = {"mode": "object", "seed": 0, "watchdog_s": 0.25, "bump_deg": 0.0,
              "bump_axis": [0.3, 1.0, 0.2], "bump_at_s": 0.0}
INBOX = 4  # frames a camera holds for its grab thread; beyond, the oldest is lost


def devices():
    return []


class PlantFeed:
    """One simulated plant and its cameras' frames (module docstring).

    Args: device ("sim" or "udp://HOST:PORT"); seed: camera noise; watchdog_s: the servo
    receiver's; grayscale: whole frames instead of object-mode tiles; paced: host-paced by
    software triggers (module docstring).
    """

    def __init__(self, device: str, seed: int = 0, watchdog_s: float = 0.25,
                 grayscale: bool = False, paced: bool = False):
        self.device = device
        self.settings = {"seed": int(seed), "watchdog_s": float(watchdog_s),
                         "mode": "grayscale" if grayscale else "object"}
        self.paced = paced
        if paced and device != "sim":
            raise ConfigError(f"plant cameras on {device}: trigger = 'software' paces the"
                              " plant by the host, which the servo lines arriving there"
                              " cannot follow; use trigger = 'line1'")
        self.hil = HilPlant(watchdog_s=watchdog_s, seed=int(seed))
        self.grayscale = grayscale
        self.names = [c.name for c in self.hil.rig]
        self.sizes = {c.name: tuple(c.size_px) for c in self.hil.rig}
        self.inboxes = {n: deque() for n in self.names}
        self.triggers = dict.fromkeys(self.names, 0)  # software triggers per camera
        self.lost = dict.fromkeys(self.names, 0)
        self.cond = threading.Condition()
        self.truth: deque[tuple[int, float, np.ndarray]] = deque(maxlen=100_000)
        self.skipped = 0
        self.users = 0
        self.bumps: dict[str, tuple] = {}  # camera -> (unit axis, deg, from [s])
        self._bumped = None  # the renderer of the rig with the bumps
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        address = self.check_device(device)
        self.listener = (None if address is None
                         else UdpServoListener(self.hil.receiver, *address))

    @staticmethod
    def check_device(device: str) -> tuple[str, int] | None:
        """None for "sim", (host, port) for "udp://HOST:PORT"; else ConfigError."""
        if device == "sim":
            return None
        host, _, port = device.removeprefix("udp://").rpartition(":")
        if not device.startswith("udp://") or not host or not port.isdigit():
            raise ConfigError(f"plant camera device {device!r}: expected sim or"
                              " udp://HOST:PORT (where the servo lines come in)")
        return host, int(port)

    def bump(self, name: str, axis, deg: float, at_s: float) -> None:
        """Camera `name` turned by deg about axis (camera frame) from at_s [s] of plant time."""
        from synthetic_data.renderer import Renderer
        from synthetic_data.smartx_rig import bumped_rig

        axis = np.asarray(axis, float)
        self.bumps[name] = (axis / np.linalg.norm(axis), float(deg), float(at_s))
        rig = bumped_rig(self.hil.rig, {n: b[:2] for n, b in self.bumps.items()})
        self._bumped = Renderer(rig, self.hil.renderer.sensor, self.hil.renderer.seed)

    def _render(self, f: int):
        """Frame f of every camera (the bumped ones from the bumped rig once knocked)."""
        frames, z_true, t_mid = self.hil.expose(f, self.grayscale)
        knocked = [n for n, (_, _, at) in self.bumps.items() if t_mid >= at]
        if knocked:
            hil = self.hil
            pose = hil.motion.pose_at(t_mid)
            points = marker_positions_world(hil.layout, z_true, pose)
            normals = led_normals_world(hil.layout, pose)
            render = (self._bumped.render_grayscale if self.grayscale
                      else self._bumped.render_object)
            moved, _ = render(f, points, normals)
            frames = [moved[i] if n in knocked else fr
                      for i, (n, fr) in enumerate(zip(self.names, frames, strict=True))]
        return frames, z_true, t_mid

    @property
    def fps(self) -> float:
        return self.hil.fps

    def link(self) -> InProcessServoSender:
        """Servo link 'sim' into this plant (refused when it is host-paced)."""
        if self.paced:
            raise ConfigError("the plant's cameras are on trigger = 'software' (host-paced):"
                              " a servo link cannot drive that plant in real time; set"
                              " trigger = 'line1' in the rig file")
        return InProcessServoSender(self.hil)

    def trigger(self, name: str) -> None:
        """Camera `name` triggered (host-paced plant): a frame is rendered once every camera
        has been triggered for it."""
        with self.cond:
            self.triggers[name] += 1
            self.cond.notify_all()

    def start(self) -> None:
        """Start the plant's time line (once, by the first camera started)."""
        if self._threads:
            return
        self.hil.warm_up()
        self.hil.t0 = self.hil.clock()
        self._threads.append(threading.Thread(target=self._run, name="plant-cameras",
                                              daemon=True))
        if self.listener is not None:
            self._threads.append(threading.Thread(
                target=self.listener.serve, args=(self.hil.deliver, self._stop),
                name="plant-servo-link", daemon=True))
        for t in self._threads:
            t.start()

    def _due(self, f: int) -> bool:
        """Wait (briefly) for frame f: True once it may be rendered; frames the plant fell
        behind on are skipped and counted."""
        if self.paced:
            with self.cond:
                if min(self.triggers.values()) > f:
                    return True
                self.cond.wait(0.05)
            return False
        hil = self.hil
        now = hil.clock()
        if now < hil.due_s(f):
            self._stop.wait(hil.due_s(f) - now)
            return False
        return True

    def _run(self) -> None:
        hil, f = self.hil, 0
        while not self._stop.is_set():
            if not self._due(f):
                continue
            newest = f if self.paced else hil.newest_exposed(hil.clock())
            if newest > f:  # behind: the frames between are lost on the links
                self.skipped += newest - f
                f = newest
            started = now_s()
            frames, z_true, t_mid = self._render(f)
            t_stamp = started if self.paced else hil.t0 + t_mid
            stamp = int(round(t_stamp * 1e9))
            self.truth.append((f, t_stamp, z_true))
            with self.cond:
                for name, image in zip(self.names, frames, strict=True):
                    box = self.inboxes[name]
                    if len(box) >= INBOX:
                        box.popleft()
                        self.lost[name] += 1
                    box.append(Grab(image, f, stamp, now_s(), f))
                self.cond.notify_all()
            f += 1

    def take(self, name: str, timeout_s: float) -> Grab | None:
        """Camera `name`'s next frame, or None after timeout_s."""
        with self.cond:
            box = self.inboxes[name]
            if not box:
                self.cond.wait(timeout_s)
            return box.popleft() if box else None

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()
        if self.listener is not None:
            self.listener.close()


_FEEDS: dict[str, PlantFeed] = {}
_FEEDS_LOCK = threading.Lock()


def plant_feed(device: str = "sim", **kw) -> PlantFeed:
    """The feed of plant `device`, made on first use (kw: PlantFeed's settings)."""
    with _FEEDS_LOCK:
        if device not in _FEEDS:
            _FEEDS[device] = PlantFeed(device, **kw)
        return _FEEDS[device]


def release_feed(feed: PlantFeed) -> None:
    """One user fewer; the last stops the feed and forgets it."""
    with _FEEDS_LOCK:
        feed.users -= 1
        if feed.users <= 0:
            feed.stop()
            _FEEDS.pop(feed.device, None)


class PlantCamera(Camera):
    """One of the plant's cameras (module docstring); its name is the rig's camera name."""

    backend = "plant"
    host_clock_stamps = True

    def open(self) -> None:
        self.feed: PlantFeed | None = None

    def configure(self, settings: CameraSettings) -> None:
        extra = dict(settings.extra)
        unknown = sorted(set(extra) - set(PLANT_KEYS))
        if unknown:
            raise self.refuse(unknown[0], extra[unknown[0]], "not a plant-camera setting"
                              f" (known: {', '.join(PLANT_KEYS)})")
        model = {**PLANT_KEYS, **extra}
        if model["mode"] not in ("object", "grayscale"):
            raise self.refuse("mode", model["mode"], "expected 'object' or 'grayscale'")
        for key in ("roi", "gain_db", "exposure_us"):
            if getattr(settings, key) is not None:
                raise self.refuse(key, getattr(settings, key), "the simulated cameras have"
                                  " the plant's own (synthetic_data.sensor_model)")
        if settings.pixel_format not in (None, "Mono8"):
            raise self.refuse("pixel_format", settings.pixel_format, "they give Mono8")
        if settings.trigger not in ("free", "line1", "software"):
            raise self.refuse("trigger", settings.trigger, "they are triggered together by"
                              " the plant's clock ('line1') or by the host ('software')")
        paced = settings.trigger == "software"
        feed = plant_feed(self.device, seed=model["seed"], watchdog_s=model["watchdog_s"],
                          grayscale=model["mode"] == "grayscale", paced=paced)
        if feed.paced != paced:
            raise self.refuse("trigger", settings.trigger, f"the cameras of plant"
                              f" {self.device} share one trigger: another camera of the rig set"
                              f" {'software' if feed.paced else 'line1'!r}")
        for key, value in feed.settings.items():
            if value != type(value)(model[key]):
                raise self.refuse(key, model[key], f"the cameras of plant {self.device} share"
                                  f" it: another camera of the rig set {value!r}")
        if self.name not in feed.names:
            raise ConfigError(f"{self.where()}: the plant has cameras {', '.join(feed.names)};"
                              " name the rig's cameras so")
        if model["bump_deg"]:
            axis = np.asarray(model["bump_axis"], float)
            if axis.shape != (3,) or not np.linalg.norm(axis) > 0:
                raise self.refuse("bump_axis", model["bump_axis"], "expected [x, y, z], not 0")
            feed.bump(self.name, axis, model["bump_deg"], model["bump_at_s"])
        rate = settings.frame_rate_hz
        if rate is not None and abs(rate - feed.fps) > 1e-9:
            raise self.refuse("frame_rate_hz", rate, f"the plant's cameras run at {feed.fps:g}"
                              " Hz")
        if self.feed is None:
            feed.users += 1
        self.feed = feed
        self.settings = settings
        self.size_px = feed.sizes[self.name]

    @property
    def queue_drops(self) -> int:
        """Frames lost in this camera's inbox (its grab thread was late)."""
        return self.feed.lost[self.name] if self.feed else 0

    def start(self) -> None:
        self.feed.start()

    def trigger(self) -> None:
        if self.settings.trigger != "software":
            raise self.refuse("trigger", "software", "the rig file sets 'line1'")
        self.feed.trigger(self.name)

    def grab(self, timeout_s: float = 1.0) -> Grab | None:
        return self.feed.take(self.name, timeout_s)

    def stop(self) -> None:
        pass

    def close(self) -> None:
        feed, self.feed = getattr(self, "feed", None), None
        if feed is not None:
            release_feed(feed)



def feed_of(cameras) -> PlantFeed | None:
    """The plant behind a rig's opened cameras (None when none is a plant camera)."""
    return next((c.feed for c in cameras if isinstance(c, PlantCamera) and c.feed), None)


def plant_rig(rig_path, device: str = "sim", queue: int = 2) -> tuple:
    """The rig file of the plant's cameras (RigFile, not yet saved), with its calibration
    (the renderer's true rig) and scene (the SmartX wing): (RigFile, Rig, MarkerLayout).
    queue 2: a loop wants the newest set, not a backlog."""
    from pathlib import Path

    from irtrack.cameras.rig_file import CameraEntry, RigFile
    from synthetic_data.smartx_rig import default_rig
    from synthetic_data.wing import default_layout

    rig = default_rig()
    entries = [CameraEntry(c.name, "plant", device, CameraSettings(trigger="line1"), "path")
               for c in rig]
    fps = float(rig.metadata.get("frame_rate_hz", 250.0))
    return (RigFile(entries, frame_rate_hz=fps, queue=queue, path=Path(rig_path)), rig,
            default_layout())
