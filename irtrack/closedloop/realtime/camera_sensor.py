"""The loop's measurements from live cameras: `irtrack-run --sensor cameras --rig RIG.toml`.

    rig's cameras (irtrack.cameras.live.LiveRig: grab threads or processes, bounded queues)
      -> frame sets by trigger count or timestamp (irtrack.cameras.sync)
      -> irtrack.pipeline.tracker.Tracker (calibration, scene) -> body frame, z1..z12

on a thread of its own, one frame set after the other; `latest()` is the newest sample, as
NatNetSensor's, for irtrack.closedloop.realtime.loop.run_realtime. A sample's exposure
midpoint is the cameras' timestamp where they stamp on this host's clock (the plant's
simulated cameras; `host_clock_stamps`), otherwise the set's first host receive time (the
camera's transfer to the host is then not counted in its age). Its latency is the time
from that midpoint to its wing shape. Per-camera frames, drops and queue drops are in
`report()`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from irtrack.closedloop.experiments.factories import register_sensor
from irtrack.records.errors import ConfigError, IrtrackError


class CameraSensorError(IrtrackError):
    """The cameras delivered nothing, or failed during the run."""


@dataclass(frozen=True, eq=False)
class CameraSample:
    """One frame set, measured: index (running count), frame_number (the set's key),
    exposure (the frame the cameras exposed, where they know it), t_mid_s [time.monotonic
    s], latency_s (t_mid -> wing shape [s]), z_mm (n_stations,) NaN where not seen."""

    index: int
    frame_number: int
    exposure: int | None
    t_mid_s: float
    latency_s: float
    z_mm: np.ndarray


@dataclass
class CameraSensorStats:
    frames: int = 0
    incomplete_sets: int = 0  # sets with a view missing
    errors: list = field(default_factory=list)


class CameraSensor:
    """Real-time sensor on a rig's live cameras.

    Args: rig: irtrack.cameras.rig_file.RigFile; calibration: irtrack.records.rig.Rig (its
    cameras are the ones opened); layout: the scene; priority: LiveRig's.
    """

    realtime = True

    def __init__(self, rig, calibration, layout, priority: str = "normal"):
        from irtrack.cameras.live import LiveRig
        from irtrack.pipeline.tracker import Tracker

        missing = [n for n in calibration.names if n not in rig.names]
        if missing:
            raise ConfigError(f"rig file {rig.path} has no camera {missing[0]!r} of the"
                              f" calibration (rig cameras: {', '.join(rig.names)}); name the"
                              " rig's cameras as the calibration's")
        self.live = LiveRig(rig, calibration.names, priority)
        self.calibration = calibration
        self.tracker = Tracker(calibration, layout)
        self.frame_rate_hz = float(rig.frame_rate_hz)
        self.samples: list[CameraSample] = []
        self.stats = CameraSensorStats()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wall_minus_mono = time.time() - time.monotonic()

    # -- the protocol of loop.Sensor, refused
    def observe(self, frame, t_mid_s, z_true_mm):
        raise ConfigError("the cameras sensor measures live cameras in real time; run it with"
                          " irtrack-run --sensor cameras --rig RIG.toml")

    def start(self, timeout_s: float = 120.0) -> None:
        """Open and start the cameras; return once the first frame set is measured."""
        self.live.open()
        for name, size in ((c.name, tuple(c.size_px)) for c in self.calibration):
            found = self.live.size_px(name)
            if found is not None and tuple(found) != size:
                self.close()
                raise ConfigError(f"camera {name} gives {found[0]} x {found[1]} px frames but"
                                  f" the calibration has it at {size[0]} x {size[1]} px: set"
                                  " its roi in the rig file, or recalibrate")
        self._thread = threading.Thread(target=self._run, name="camera-sensor", daemon=True)
        self._thread.start()
        t0 = time.monotonic()
        while not self.samples:
            if self.stats.errors or not self._thread.is_alive():
                self.close()
                raise CameraSensorError(self.stats.errors[0] if self.stats.errors else
                                        "the cameras stopped before the first frame set")
            if time.monotonic() - t0 > timeout_s:
                self.close()
                raise CameraSensorError(f"no frame set from the cameras in {timeout_s:g} s;"
                                        " check them with irtrack-cameras check --rig")
            time.sleep(0.01)

    def _run(self) -> None:
        try:
            for fs in self.live.frame_sets():
                if self._stop.is_set():
                    return
                self._measure(fs)
        except Exception as exc:  # noqa: BLE001 - reported by start() or the summary
            self.stats.errors.append(f"{type(exc).__name__}: {exc}")

    def _measure(self, fs) -> None:
        grabs = list(fs.grabs.values())
        stamped = all(getattr(self.live.cameras[c], "host_clock_stamps", False)
                      for c in fs.grabs)
        if stamped:
            t_mid = min(g.camera_time_ns for g in grabs) * 1e-9
        else:
            t_mid = min(g.host_time_s for g in grabs) - self._wall_minus_mono
        result = self.tracker.process(fs.images, fs.key / self.frame_rate_hz)
        done = time.monotonic()
        with self._lock:
            self.stats.frames += 1
            self.stats.incomplete_sets += bool(fs.missing)
            self.samples.append(CameraSample(self.stats.frames, fs.key, grabs[0].exposure,
                                             t_mid, done - t_mid, result.z_mm))
        self.tracker.finish_set()

    def latest(self) -> CameraSample | None:
        with self._lock:
            return self.samples[-1] if self.samples else None

    def report(self) -> dict:
        """Per camera: frames, drops, late, queue drops, rate (LiveRig.report)."""
        return self.live.report()

    def close(self) -> None:
        """Stop measuring and close the cameras (idempotent)."""
        self._stop.set()
        self.live.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def __enter__(self) -> CameraSensor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_camera_sensor(scenario, params):
    """Sensor "cameras" of the closed loop's factories: refused outside irtrack-run's
    real-time path (which builds CameraSensor from --rig, --calibration, --scene)."""
    raise ConfigError("--sensor cameras runs in real time: irtrack-run --sensor cameras --rig"
                      " RIG.toml --calibration CAL.toml --scene SCENE.toml --servo-link URL")


register_sensor("cameras", make_camera_sensor)
