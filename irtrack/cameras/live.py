"""An opened rig: its cameras grabbing (in grab threads, or by the reader), frame sets out.

    with LiveRig(RigFile.load("cameras.toml")) as live:
        for frame_set in live.frame_sets(max_sets=100):
            ...                      # FrameSet: key, {camera: Grab}, missing cameras
        live.report()                # per camera: frames, drops, late, queue drops, rate

Each trigger group (the cameras on one trigger; a free-running camera alone:
irtrack.cameras.groups) has a grab thread (pypylon and OpenCV release the GIL while they
wait) that takes its cameras' frames in turn, a round per exposure, and puts them in
per-camera bounded queues of `queue` frames; a full queue drops its oldest frame and counts
it, so latency cannot grow. With `acquisition = "reader"` (the default, "auto", for a rig
on one trigger with counter sync) there is no grab thread: the reader takes the group's
round itself whenever the queues are empty, and the frames that come while it tracks wait
in the cameras' drivers. With the rig file's `acquisition = "processes"` each
camera grabs in a process of its own instead and hands its frames over in shared memory
(irtrack.cameras.shm: no copy to the reader; a frame set's images are then valid until the
set after the next is asked for). Cameras on software trigger are triggered by the reader,
one set at a time and no faster than frame_rate_hz: the next trigger waits until the reader
took the last set, so no frame is skipped however slow the host.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path

from irtrack.cameras.backend import (
    Camera,
    CameraSettings,
    Grab,
    camera_class,
    now_s,
    raise_priority,
)
from irtrack.cameras.groups import TriggerGroup, trigger_groups
from irtrack.cameras.rig_file import RigFile
from irtrack.cameras.sync import FrameSet, Grouper
from irtrack.records.errors import FrameError


class Mailbox:
    """Per-camera bounded queues of Grabs behind one condition; a full queue drops its
    oldest (counted in `drops`).

    The reader is woken once per frame set, not once per frame: when every camera it
    waits for (`get`'s wanted: those missing from the oldest set) has a frame waiting, or
    one camera has two (a camera that stopped delivering holds no one up: its set goes on
    by the Grouper's rules), or a grab thread ends (`wake`)."""

    def __init__(self, cameras, size: int):
        self.queues = {c: deque() for c in cameras}
        self.size = int(size)
        self.drops = dict.fromkeys(cameras, 0)
        self.cond = threading.Condition()
        self.wanted = list(self.queues)

    def put(self, frames) -> None:
        """Queue [(camera, Grab), ...] (a trigger group's round) under one lock take."""
        if not frames:
            return
        with self.cond:
            for camera, grab in frames:
                q = self.queues[camera]
                if len(q) >= self.size:
                    q.popleft()
                    self.drops[camera] += 1
                q.append(grab)
            if (any(len(self.queues[c]) > 1 for c, _ in frames)
                    or all(self.queues[c] for c in self.wanted)):
                self.cond.notify()

    def wake(self) -> None:
        """Wake the reader (a grab thread ended)."""
        with self.cond:
            self.cond.notify_all()

    def get(self, timeout_s: float, wanted=None) -> tuple[str, Grab] | None:
        """The waiting grab received first (any camera), or None after timeout_s; wanted:
        the cameras whose frames would complete a set (default all)."""
        with self.cond:
            if not any(self.queues.values()):
                self.wanted = list(wanted or self.queues)
                if timeout_s > 0:
                    self.cond.wait(timeout_s)
            heads = [(q[0].host_time_s, c) for c, q in self.queues.items() if q]
            if not heads:
                return None
            _, c = min(heads)
            return c, self.queues[c].popleft()


class LiveRig:
    """The cameras of a rig file (or the `names` of them), opened and configured.

    priority: "normal", or "realtime" = the grab threads (acquisition = "reader": the
    reader's thread, which grabs and tracks) at SCHED_FIFO 1 where the system allows it;
    when it does not, `priority_note` says why and they grab at normal priority.
    Raises ConfigError naming the camera when one cannot be opened or refuses a setting.
    """

    def __init__(self, rig: RigFile, names: list[str] | None = None,
                 priority: str = "normal"):
        self.priority = priority
        self.priority_note: str | None = None
        self.rig = rig
        self.entries = [rig.camera(n) for n in (names or rig.names)]
        self.names = [e.name for e in self.entries]
        self.cameras: dict[str, Camera] = {}
        self.errors: list[str] = []
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []  # one per trigger group
        self.groups: list[TriggerGroup] = []
        self.mailbox = Mailbox(self.names, rig.queue)
        self.procs = None
        if rig.acquisition_mode == "processes":
            from irtrack.cameras.shm import ProcessRig

            # slots: the queue, the sets the reader holds (2) and the grouper's
            self.procs = ProcessRig(self.entries, rig.frame_rate_hz, rig.queue + 4, priority)
        self.grouper: Grouper | None = None
        self.sets = 0
        self.started_s: float | None = None

    @property
    def period_s(self) -> float:
        return 1.0 / self.rig.frame_rate_hz

    def open(self) -> LiveRig:
        try:
            if self.procs is not None:
                self.procs.open()
                self.cameras = dict(self.procs.cameras)
                return self
            for e in self.entries:
                cam = camera_class(e.backend)(e.name, e.device)
                self.cameras[e.name] = cam
                cam.open()
                s = e.settings
                if s.frame_rate_hz is None:
                    s = CameraSettings(**{**s.__dict__, "frame_rate_hz": self.rig.frame_rate_hz})
                cam.configure(s)
        except BaseException:
            self.close()
            raise
        return self

    def size_px(self, name: str) -> tuple[int, int] | None:
        return self.cameras[name].size_px

    def _triggered(self) -> list[Camera]:
        cams = [c for c in self.cameras.values() if c.settings.trigger == "software"]
        shared = [c for c in self.cameras.values() if c.shared_trigger]
        return cams + shared[:1]

    def start(self) -> None:
        ptp = all(c.settings.ptp for c in self.cameras.values())
        self.grouper = Grouper(self.names, self.period_s, self.rig.sync, self.rig.tolerance,
                               self.rig.max_wait_s, max(2 * self.rig.queue, 4), ptp,
                               on_refused=lambda g: self._release((g,)))
        if self.procs is not None:
            self.procs.start()
            self.mailbox = self.procs
            self.started_s = now_s()
            return
        epoch = now_s()
        for cam in self.cameras.values():
            cam.trigger_epoch_s = epoch
            cam.start()
        self.groups = trigger_groups(self.cameras, self.wait_s, self.rig.queue)
        self.started_s = now_s()
        if self.rig.acquisition_mode == "reader":  # the reader grabs (frame_sets): no threads
            return
        for group in self.groups:
            t = threading.Thread(target=self._grab_loop, args=(group,), daemon=True,
                                 name=f"grab-{'+'.join(group.names)}")
            t.start()
            self._threads.append(t)

    @property
    def wait_s(self) -> float:
        """How long a trigger group's round waits for a camera behind [s]: the timestamp
        tolerance of a period, at most max_wait_s."""
        return min(self.rig.tolerance * self.period_s, self.rig.max_wait_s)

    def _grab_loop(self, group: TriggerGroup) -> None:
        if self.priority == "realtime":
            self.priority_note = raise_priority() or self.priority_note
        try:
            while not self._stop.is_set() and not group.finished:
                group.round(0.2, self.mailbox.put)
        except Exception as exc:  # reported by the reader, one line
            self.errors.append(f"camera {group.current}: {exc}")
        finally:
            self.mailbox.wake()

    def _all_finished(self) -> bool:
        if self.procs is not None:
            return all(c.finished for c in self.cameras.values())
        if self.rig.acquisition_mode == "reader":
            return self.groups[0].finished
        return all(g.finished or not t.is_alive()
                   for g, t in zip(self.groups, self._threads, strict=True))

    def frame_sets(self, max_sets: int | None = None) -> Iterator[FrameSet]:
        """Frame sets in order until max_sets, the sources played out, or a camera failed."""
        if self.grouper is None:
            self.start()
        if self.rig.acquisition_mode == "reader" and self.priority == "realtime":
            self.priority_note = raise_priority() or self.priority_note
        triggered = self._triggered()
        out: deque[FrameSet] = deque()
        held: deque[FrameSet] = deque()  # the sets given out whose frames may still be read
        t_next = time.perf_counter()
        while max_sets is None or self.sets < max_sets:
            if triggered and not out:  # one set at a time: the next trigger now
                time.sleep(max(0.0, t_next - time.perf_counter()))
                t_next = time.perf_counter() + self.period_s
                for cam in triggered:
                    cam.trigger()
            want = self.grouper.next_key
            last_grab = time.perf_counter()
            while not out or (triggered and out[-1].key < want):
                self._raise_errors()
                got = self._get(0.05)
                if got is not None:
                    last_grab = time.perf_counter()
                    out.extend(self.grouper.add(*got))
                    continue
                if triggered and time.perf_counter() - last_grab > self.rig.max_wait_s:
                    raise FrameError(f"no camera delivered a frame within max_wait_s ="
                                     f" {self.rig.max_wait_s:g} s of the trigger of set {want};"
                                     " check the cameras (irtrack-cameras check) or raise"
                                     " max_wait_s in the rig file")
                out.extend(self.grouper.tick(now_s()))
                if not out and self._all_finished():
                    out.extend(self.grouper.flush())
                    if not out:
                        return
                    break
            while out and (max_sets is None or self.sets < max_sets):
                self.sets += 1
                held.append(out.popleft())
                yield held[-1]
                while len(held) > 1:  # the set before: its frames are free again
                    self._release(held.popleft().grabs.values())

    def _get(self, timeout_s: float) -> tuple[str, Grab] | None:
        """The next grab for the Grouper, from the queues; with acquisition = "reader" the
        trigger group's round is grabbed here first when they are empty."""
        wanted = self.grouper.wanted()
        if self.rig.acquisition_mode == "reader" and not any(self.mailbox.queues.values()):
            group = self.groups[0]
            try:
                group.round(timeout_s, self.mailbox.put)
            except Exception as exc:  # one line, as from a grab thread
                self.errors.append(f"camera {group.current}: {exc}")
                self._raise_errors()
            timeout_s = 0.0
        return self.mailbox.get(timeout_s, wanted)

    def _release(self, grabs) -> None:
        if self.procs is not None:
            self.procs.release(grabs)

    def _raise_errors(self) -> None:
        if self.procs is not None:
            self.errors = self.errors or self.procs.errors()
            self.priority_note = self.priority_note or self.procs.priority_note
        if self.errors:
            raise FrameError(self.errors[0] + "; the run stopped there")

    def report(self) -> dict:
        """Per camera: frames, drops, late, off-time, queue drops, rate and clock figures."""
        rep = self.grouper.report() if self.grouper else {}
        for name, cam in self.cameras.items():
            if name in rep:
                rep[name]["queue_drops"] = (self.mailbox.drops[name]
                                            + int(getattr(cam, "queue_drops", 0)))
        return rep

    def close(self) -> None:
        self._stop.set()
        if self.procs is not None:
            self.procs.close()
            return
        for t in self._threads:
            t.join(timeout=2.0)
        for cam in self.cameras.values():
            try:
                cam.stop()
            finally:
                cam.close()

    def __enter__(self) -> LiveRig:
        return self.open()

    def __exit__(self, *exc) -> bool:
        self.close()
        return False


class LiveSource:
    """A rig's frame sets where irtrack-track reads a dataset folder (FrameSource's reading
    side): `cameras`, `check_sizes`, and iteration over (set key, {camera: image}).

    Args: rig file path; names: the cameras to open (default all); max_sets: stop after.
    """

    def __init__(self, rig_path: Path, names: list[str] | None = None,
                 max_sets: int | None = None):
        self.path = Path(rig_path)
        self.rig = RigFile.load(rig_path)
        self.cameras = list(names or self.rig.names)
        self.max_sets = max_sets
        self.unreadable: list = []
        self.live: LiveRig | None = None

    def open(self) -> LiveSource:
        self.live = LiveRig(self.rig, self.cameras).open()
        return self

    def check_sizes(self, sizes_px: dict[str, tuple[int, int]], where: str) -> None:
        """FrameError unless every camera delivers frames of the size `where` has for it."""
        for camera, size in sizes_px.items():
            found = self.live.size_px(camera) if camera in self.cameras else None
            if found is not None and tuple(found) != tuple(size):
                raise FrameError(f"camera {camera} of rig file {self.path} gives {found[0]} x"
                                 f" {found[1]} px frames but {where} has it at {size[0]} x"
                                 f" {size[1]} px: set its roi, or recalibrate")

    def __iter__(self) -> Iterator[tuple[int, dict]]:
        for fs in self.live.frame_sets(self.max_sets):
            yield fs.key, fs.images

    def report(self) -> dict:
        """Per camera: frames, drops, late, queue drops, rate_hz, clock (LiveRig.report)."""
        return self.live.report()

    def close(self) -> None:
        if self.live is not None:
            self.live.close()

    def __enter__(self) -> LiveSource:
        return self.open()

    def __exit__(self, *exc) -> bool:
        self.close()
        return False
