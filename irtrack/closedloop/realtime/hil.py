"""Hardware in the loop: the simulated wing as the physical system, in real time
(`irtrack-serve --plant`).

    servo lines (UDP or in-process) -> ServoReceiver (sequence, watchdog) -> servos at their
    arrival times -> plant (1.5 kHz, synthetic_data.plant) -> LEDs -> five cameras at
    250 FPS (object mode) -> irtrack.pipeline.tracker.Tracker -> NatNet frames

The plant's time is the wall clock since `run` started. Camera frame f is exposed over
[f / fps, f / fps + exposure]; once that has passed on the wall clock the plant is advanced to
its midpoint, the cameras render it and the tracker measures it, and the frame is streamed
with its mid-exposure stamp. A command is applied at the fine plant step of its arrival; the
watchdog (hold the last command, then neutral) runs on the same clock. When rendering and
tracking fall behind the frame rate, frames are skipped (counted): the newest exposed frame
is always the next one measured, as a latest-frame-wins host would.

Each frame also carries a NatNet device "servo_link" (SERVO_CHANNELS): the receiving end's
counters, so that the host sees what arrived. The plant's true z never leaves this process;
`HilStats` compares it with what the tracker measured.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from irtrack.closedloop.sim.vision_sensor import DEFAULT_MOTION
from irtrack.links.natnet.model import DeviceModel, Stamps, StreamFrame, StreamModel
from irtrack.links.natnet.server import CLOCK_HZ, NatNetServer
from irtrack.links.servo_link import ServoReceiver, ServoSender
from irtrack.pipeline.tracker import Tracker
from irtrack.records.errors import ConfigError
from synthetic_data.plant import N_STATIONS, MorphingPlant, PlantParams
from synthetic_data.renderer import Renderer
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import default_layout, led_normals_world, marker_positions_world

SERVO_DEVICE_ID = 1
SERVO_CHANNELS = ("received", "accepted", "lost", "stale", "corrupt", "watchdog_trips",
                  "neutral", "last_seq")


@dataclass
class HilStats:
    """frames: streamed; skipped_frames: exposed but never measured (behind the frame rate);
    max_lag_s: the longest a frame waited after its exposure before it was measured;
    z_error_mm: per frame, measured - true z of every station (for the RMS)."""

    frames: int = 0
    skipped_frames: int = 0
    max_lag_s: float = 0.0
    z_error_mm: list = field(default_factory=list)

    @property
    def vision_rms_mm(self) -> float:
        err = np.asarray(self.z_error_mm)
        ok = np.isfinite(err)
        return float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else float("nan")


class HilPlant:
    """The simulated wing, servos, cameras and tracker, run against the wall clock.

    Args:
        params: plant parameters (default synthetic_data/plant.toml).
        watchdog_s: the servo receiver's watchdog [s].
        seed: camera noise seed.
        clock: wall clock [s] (time.monotonic); its ticks stamp the NatNet frames.
    """

    def __init__(self, params: PlantParams | None = None, watchdog_s: float = 0.25,
                 seed: int = 0, clock=time.monotonic):
        self.rig = default_rig()
        self.layout = default_layout()
        self.renderer = Renderer(self.rig, seed=seed)
        self.tracker = Tracker(self.rig, self.layout)
        self.plant = MorphingPlant(params)
        self.receiver = ServoReceiver(N_STATIONS, watchdog_s)
        self.fps = float(self.rig.metadata.get("frame_rate_hz", 250.0))
        self.exposure_s = float(self.renderer.sensor.exposure_s)
        self.motion = DEFAULT_MOTION
        self.model = StreamModel.from_layout(self.layout, devices=(
            DeviceModel(SERVO_DEVICE_ID, "servo_link", SERVO_CHANNELS),))
        self.clock = clock
        self.stats = HilStats()
        self._inbox: deque[tuple[float, bytes]] = deque()  # (arrival [clock s], line)
        self._steps = 0  # fine plant steps done
        self.t0: float | None = None

    def warm_up(self) -> None:
        """Compile and prime what the first frame would otherwise pay for (numba kernels, the
        tracker's acquisition), on a throwaway plant: the wing at rest at t = 0."""
        MorphingPlant(self.plant.params).advance(np.zeros(N_STATIONS), 1)
        pose = self.motion.pose_at(0.0)
        points = marker_positions_world(self.layout, self.plant.z_mm, pose)
        frames, _ = self.renderer.render_object(0, points, led_normals_world(self.layout, pose))
        self.tracker.process(frames, 0.0)

    def deliver(self, line: bytes, arrival_s: float | None = None) -> None:
        """A servo line arrived (thread-safe): applied at its arrival time."""
        self._inbox.append((self.clock() if arrival_s is None else arrival_s, bytes(line)))

    # -- the plant's time line
    def _advance(self, t_s: float) -> None:
        """Integrate the plant to t_s [s since t0]: each servo line is fed to the receiver at
        its arrival; between arrivals the receiver's command is held, up to the fine step
        where its watchdog expires, from where it is neutral."""
        h = self.plant.h
        rx = self.receiver
        goal = int(round(t_s / h))
        while True:
            arrival = self._inbox[0][0] - self.t0 if self._inbox else None
            if arrival is not None and arrival > t_s:
                arrival = None
            end = goal if arrival is None else int(round(arrival / h))
            if not rx.tripped:  # stop where the watchdog expires
                end = min(end, int(np.floor((rx.last_accepted_s + rx.watchdog_s) / h)) + 1)
            n = end - self._steps
            if n > 0:
                self.plant.advance(rx.command_deg(self._steps * h), n)
                self._steps += n
            rx.check(self._steps * h + h / 2)
            if arrival is not None and self._steps >= int(round(arrival / h)):
                rx.feed(self._inbox.popleft()[1], arrival)
            elif arrival is None and self._steps >= goal:
                return

    def _device_values(self, now_s: float) -> np.ndarray:
        s = self.receiver.stats
        last = self.receiver.last
        return np.array([s.received, s.accepted, s.lost, s.stale, s.corrupt, s.watchdog_trips,
                         float(self.receiver.check(now_s)), -1 if last is None else last.seq],
                        dtype=np.float64)

    def expose(self, f: int, grayscale: bool = False) -> tuple[list, np.ndarray, float]:
        """Advance the plant to frame f's exposure midpoint and render the cameras:
        (one frame per camera: ObjectFrame, or whole (h, w) frames with grayscale, the
        plant's true z (12,) [mm], t_mid [s since t0])."""
        t_mid = f / self.fps + self.exposure_s / 2
        self._advance(t_mid)
        z_true = self.plant.z_mm.copy()
        pose = self.motion.pose_at(t_mid)
        points = marker_positions_world(self.layout, z_true, pose)
        render = self.renderer.render_grayscale if grayscale else self.renderer.render_object
        frames, _ = render(f, points, led_normals_world(self.layout, pose))
        return frames, z_true, t_mid

    def measure(self, f: int) -> StreamFrame:
        """Advance to frame f's exposure midpoint, render, track: its StreamFrame."""
        frames, z_true, t_mid = self.expose(f)
        received = self.clock()
        result = self.tracker.process(frames, t_mid)
        self.stats.z_error_mm.append(result.z_mm - z_true)
        stamps = Stamps(t_mid, round((self.t0 + t_mid) * CLOCK_HZ), round(received * CLOCK_HZ))
        return StreamFrame.from_result(result, f, stamps,
                                       {SERVO_DEVICE_ID: self._device_values(t_mid)})

    def due_s(self, f: int) -> float:
        """The end of frame f's exposure on the clock [s]."""
        return self.t0 + f / self.fps + self.exposure_s

    def newest_exposed(self, now_s: float) -> int:
        """The newest frame whose exposure has ended at now_s [clock s]."""
        return int(np.floor((now_s - self.t0 - self.exposure_s) * self.fps))

    def run(self, server: NatNetServer, stop: threading.Event,
            duration_s: float | None = None) -> HilStats:
        """Stream frames in real time until `stop` is set (or duration_s has passed)."""
        self.warm_up()
        self.t0 = self.clock()
        f = 0
        while not stop.is_set():
            due = self.due_s(f)
            now = self.clock()
            if now < due:
                stop.wait(due - now)
                continue
            newest = self.newest_exposed(now)
            if newest > f:  # behind: measure the newest exposed frame
                self.stats.skipped_frames += newest - f
                f = newest
                due = self.due_s(f)
            if duration_s is not None and f / self.fps >= duration_s:
                break
            self.stats.max_lag_s = max(self.stats.max_lag_s, now - due)
            server.send(self.measure(f))
            self.stats.frames += 1
            f += 1
        return self.stats


class InProcessServoSender(ServoSender):
    """Servo link 'sim': the lines go straight to an in-process HilPlant (same format and
    receiver rules as over UDP, no socket)."""

    kind = "sim"

    def __init__(self, hil: HilPlant, clock=time.monotonic):
        super().__init__(clock)
        self.hil = hil

    def _write(self, line: bytes) -> None:
        self.hil.deliver(line)


class InProcessHil:
    """`irtrack-serve --plant` inside this process, for `--servo-link sim`: a HilPlant on a
    thread, streaming NatNet on (address, command_port, data_port).

        with InProcessHil(params, "127.0.0.1", 1510) as hil:
            link = hil.link()
    """

    START_TIMEOUT_S = 120.0

    def __init__(self, params: PlantParams | None = None, address: str = "127.0.0.1",
                 command_port: int = 1510, data_port: int | None = None, seed: int = 0):
        self.plant = HilPlant(params, seed=seed)
        self.server = NatNetServer(self.plant.model, address, command_port,
                                   command_port + 1 if data_port is None else data_port)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.plant.run, args=(self.server, self._stop),
                                        name="hil-plant", daemon=True)

    def link(self) -> InProcessServoSender:
        return InProcessServoSender(self.plant)

    def __enter__(self) -> InProcessHil:
        """Start the plant; return once it streams (its kernels may compile first)."""
        self._thread.start()
        t0 = time.monotonic()
        while self.plant.stats.frames == 0 and self._thread.is_alive():
            if time.monotonic() - t0 > self.START_TIMEOUT_S:
                self.__exit__()
                raise ConfigError(f"the in-process plant streamed nothing in"
                                  f" {self.START_TIMEOUT_S:g} s; is the host overloaded?")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.close()
