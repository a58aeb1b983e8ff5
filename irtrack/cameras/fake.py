"""Fake cameras at the Camera interface: what the pylon emulator cannot show.

A FakeCamera plays a dataset camera folder (device = its path, as the folder backend; played forth
and back, see `frame_of`) with
a model of a real camera's timing, all seeded:

    exposure k at t_k = t0 + k / frame_rate_hz (one trigger for the rig; t0 the second
        period boundary of the host clock after the rig's trigger epoch, trigger_epoch_s,
        else after start: fakes started apart, even in other processes, share it)
    camera timestamp = (t_k + clock_offset_s) * (1 + drift_ppm 1e-6) + N(0, jitter_us)
        (ptp = true: offset and drift 0, as cameras on one PTP clock)
    frame lost on the link: every drop_every-th frame (k + 1 divisible), counter skips it
    host path: arrival t_k + latency_ms + |N(0, host_jitter_us)|; with slow = s > 0 the
        camera's host path takes (1 + s) periods per frame and its queue of `queue` frames
        drops the oldest (counted in queue_drops)

Settings in [cameras.NAME.extra]: jitter_us, host_jitter_us, latency_ms, drop_every, slow,
queue, clock_offset_s, drift_ppm, seed, realtime (true: grab() waits until the frame's host
time; false: returns at once with the modelled host time, for tests), preload (true: every
frame decoded at configure, so that a benchmark's grabs do not decode PNGs).
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np

from irtrack.cameras.backend import CameraSettings, Grab, now_s, wait_until
from irtrack.cameras.folder import FolderCamera

FAKE_KEYS = {"jitter_us": 0.0, "host_jitter_us": 0.0, "latency_ms": 1.0, "drop_every": 0,
             "slow": 0.0, "queue": 4, "clock_offset_s": 0.0, "drift_ppm": 0.0, "seed": 0,
             "realtime": False, "preload": False}


def devices():
    return []


class FakeCamera(FolderCamera):
    """A dataset camera folder with modelled timestamps, jitter, drops and a slow host path."""

    backend = "fake"

    def configure(self, settings: CameraSettings) -> None:
        extra = dict(settings.extra)
        unknown = set(extra) - set(FAKE_KEYS)
        if unknown:
            name = sorted(unknown)[0]
            raise self.refuse(name, extra[name], f"not a fake-camera setting (known:"
                              f" {', '.join(FAKE_KEYS)})")
        self.model = {**FAKE_KEYS, **extra}
        self._images: dict = {}
        plain = CameraSettings(pixel_format=settings.pixel_format,
                               frame_rate_hz=settings.frame_rate_hz, trigger="free")
        super().configure(plain)
        self.settings = settings
        self.queue_drops = 0
        if self.model["preload"]:
            for k in range(max(2 * (len(self._frames) - 1), 1)):
                self.read(k)

    def trigger(self) -> None:
        raise self.refuse("trigger", "software", "fake cameras model a hardware trigger;"
                          " use trigger = 'line1' or 'free'")

    def start(self) -> None:
        super().start()
        m = self.model
        self._rng = np.random.default_rng(int(m["seed"]))
        period = self.period_s
        epoch = now_s() if self.trigger_epoch_s is None else self.trigger_epoch_s
        self._t0 = math.ceil(epoch / period + 1) * period if m["realtime"] else 0.0
        self._k = 0  # next exposure to arrive
        self._queue: deque[tuple[int, float, float]] = deque()  # (k, t_k, arrival)
        self._free_at = -math.inf
        self._service = (1.0 + float(m["slow"])) * period if m["slow"] > 0 else 0.0
        self.queue_drops = 0
        self._ahead: tuple[int, float, float] | None = None
        self._held: tuple[int, float, float] | None = None

    def _arrival(self) -> tuple[int, float, float]:
        """The next exposure that reaches the host, (k, t_k, arrival time), consumed."""
        if self._ahead is None:
            m = self.model
            while m["drop_every"] and (self._k + 1) % int(m["drop_every"]) == 0:
                self._k += 1  # lost on the link
            k = self._k
            self._k += 1
            t_k = self._t0 + k * self.period_s
            jitter = m["host_jitter_us"] * 1e-6
            late = abs(self._rng.normal(0.0, jitter)) if jitter else 0.0
            self._ahead = (k, t_k, t_k + m["latency_ms"] * 1e-3 + late)
        return self._ahead

    def _take(self) -> tuple[int, float, float]:
        a, self._ahead = self._arrival(), None
        return a

    def _deliver(self) -> tuple[int, float, float]:
        """(k, t_k, delivery time) of the next frame the host path gives out."""
        if self._held is not None:
            held, self._held = self._held, None
            return held
        if not self._queue:
            self._queue.append(self._take())
        start = max(self._free_at, self._queue[0][2])
        while self._arrival()[2] <= start:  # arrived while the path was busy: queued
            self._queue.append(self._take())
            if len(self._queue) > int(self.model["queue"]):
                self._queue.popleft()  # the oldest dropped
                self.queue_drops += 1
        k, t_k, arrival = self._queue.popleft()
        self._free_at = start + self._service
        return k, t_k, max(arrival, start) + self._service

    def grab(self, timeout_s: float = 1.0) -> Grab | None:
        m = self.model
        k, t_k, delivered = self._deliver()
        if m["realtime"]:
            if not wait_until(delivered, timeout_s, now_s):
                self._held = (k, t_k, delivered)  # not yet: the same frame next call
                return None
            delivered = now_s()
        offset, drift = (0.0, 0.0) if self.settings.ptp else (m["clock_offset_s"],
                                                              m["drift_ppm"] * 1e-6)
        stamp = (t_k + offset) * (1.0 + drift) + self._rng.normal(0.0, m["jitter_us"] * 1e-6)
        return Grab(self.read(k), k, int(round(stamp * 1e9)), delivered, self.frame_of(k))

    def frame_of(self, k: int) -> int:
        """The dataset frame exposure k shows: the folder played forth and back (0..n-1,
        n-2..1, 0, ...), so that the motion stays continuous however long the run."""
        n = len(self._frames)
        j = k % max(2 * (n - 1), 1)
        return self._frames[j if j < n else 2 * (n - 1) - j]

    def read(self, k: int):
        """The image of exposure k (each dataset frame decoded once, then shared)."""
        frame = self.frame_of(k)
        if frame not in self._images:
            self._images[frame] = self._source.read(frame, Path(self.device).name)
        return self._images[frame]
