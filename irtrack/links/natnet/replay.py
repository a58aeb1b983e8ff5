"""A recorded dataset, tracked by irtrack.pipeline.tracker.Tracker (or, given marker sets, by
irtrack.bodies: irtrack.links.natnet.bodies), as StreamFrames at its frame rate.

    replay = DatasetReplay(FrameSource(dir), rig, layout, fps=250.0, repeat=True)
    for frame in replay:          # paced: frame k leaves no earlier than start + k / fps
        server.send(frame)

The first pass reads and tracks each frame set as irtrack-track does (a fresh Tracker, the
dataset's frames in order, time_s = frame / fps), so that the positions streamed equal
irtrack-track's markers CSV; the PNGs of the next frame sets are decoded on threads
meanwhile. When reading and tracking are slower than the frame rate the schedule slips
(counted in `late_frames`) instead of piling up. With `repeat`, later passes replay the
tracked frames from memory on the same schedule; frame numbers are the dataset's own, so
they repeat, while the timestamps keep increasing.

Stamps: mid-exposure = the frame's slot in the schedule (when the replay "exposes" it),
data received = its images read, or the slot if they were read ahead of it (and when
replayed from memory), transmit = set by the server; so the latency a client computes is
this host's tracking time (and the reading it waited for).
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

from irtrack.io.framesource import FrameSource
from irtrack.links.natnet.model import Stamps, StreamFrame
from irtrack.links.natnet.server import CLOCK_HZ, clock_ticks
from irtrack.pipeline.tracker import Tracker, TrackerConfig
from irtrack.records.errors import ConfigError
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig


@dataclass
class ReplayStats:
    """frames: streamed; tracked: frame sets tracked (first pass); passes: completed passes;
    late_frames: frames whose slot had passed when they were ready (tracking slower than the
    frame rate)."""

    frames: int = 0
    tracked: int = 0
    passes: int = 0
    late_frames: int = 0


class DatasetReplay:
    """Iterable of StreamFrames of a dataset (see the module docstring).

    Args:
        source: the dataset's frames.
        rig: the calibration, restricted to the cameras with frames.
        layout: the scene.
        fps: the dataset's frame rate [Hz].
        config: tracker settings (as irtrack-track's).
        repeat: loop the dataset until the consumer stops iterating.
        bodies: marker sets to track instead of the scene (layout then unused).
        clock / sleep: the time source [ticks of CLOCK_HZ] and how to wait [s].
    """

    def __init__(self, source: FrameSource, rig: Rig, layout: MarkerLayout, fps: float,
                 config: TrackerConfig | None = None, repeat: bool = False,
                 clock: Callable[[], int] = clock_ticks,
                 sleep: Callable[[float], None] = time.sleep, bodies=None):
        if not fps > 0:
            raise ConfigError(f"frame rate {fps} Hz: expected > 0")
        self.source, self.rig, self.layout = source, rig, layout
        self.fps = float(fps)
        self.config = config or TrackerConfig()
        self.repeat = repeat
        self.clock, self.sleep = clock, sleep
        self.stats = ReplayStats()
        self.names = list(rig.names)
        self.readers = max(2, min(8, os.cpu_count() or 2))
        self.bodies = bodies

    def _tracking(self) -> Callable[[dict, int, Stamps], StreamFrame]:
        """(images, frame number, stamps) -> StreamFrame, with a fresh tracker."""
        if self.bodies is not None:
            from irtrack.links.natnet.bodies import body_tracking

            return body_tracking(self.rig, self.bodies, self.fps)
        tracker = Tracker(self.rig, self.layout, self.config)
        return lambda images, number, stamps: StreamFrame.from_result(
            tracker.process(images, number / self.fps), number, stamps)

    def _slot(self, k: int) -> int:
        """Wait for slot k of the schedule; the mid-exposure stamp of its frame."""
        due = self._start + round(k * CLOCK_HZ / self.fps)
        now = self.clock()
        if now < due:
            self.sleep((due - now) / CLOCK_HZ)
            return due
        if k:
            self.stats.late_frames += 1
            self._start = now - round(k * CLOCK_HZ / self.fps)  # the schedule slips
        return now

    def _read(self, number: int) -> tuple[dict, int]:
        """The frame set's images of the rig's cameras, and when they were in memory."""
        images = self.source.read_set(number)
        return {c: im for c, im in images.items() if c in self.names}, self.clock()

    def _frame_sets(self) -> Iterator[tuple[int, dict, int]]:
        """(frame number, images, read time) in order; `readers` frame sets are decoded at
        once on threads (PNG decoding releases the GIL), ahead of the tracker. A live
        source (irtrack.cameras.live.LiveSource: iterable, no read_set) is read as it
        delivers."""
        if not hasattr(self.source, "read_set"):
            for number, images in self.source:
                yield number, {c: im for c, im in images.items() if c in self.names}, self.clock()
            return
        pool = ThreadPoolExecutor(max_workers=self.readers, thread_name_prefix="png")
        pending: deque = deque()
        numbers = iter(self.source.frames)
        try:
            while True:
                while len(pending) < self.readers:
                    number = next(numbers, None)
                    if number is None:
                        break
                    pending.append((number, pool.submit(self._read, number)))
                if not pending:
                    return
                number, future = pending.popleft()
                yield (number, *future.result())
        finally:
            pool.shutdown(wait=False, cancel_futures=True)

    def __iter__(self) -> Iterator[StreamFrame]:
        self._start = self.clock()
        epoch = self._start
        track = self._tracking()
        cached: list[StreamFrame] = []
        k = 0
        for number, images, read_at in self._frame_sets():
            mid = self._slot(k)
            received = max(mid, read_at)
            frame = track(images, number, Stamps((mid - epoch) / CLOCK_HZ, mid, received))
            self.stats.tracked += 1
            cached.append(frame)
            self.stats.frames += 1
            k += 1
            yield frame
        self.stats.passes = 1
        while self.repeat and cached:
            for frame in cached:
                mid = self._slot(k)
                self.stats.frames += 1
                k += 1
                yield replace(frame, stamps=Stamps((mid - epoch) / CLOCK_HZ, mid, mid))
            self.stats.passes += 1
