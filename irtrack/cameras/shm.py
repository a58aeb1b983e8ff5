"""Grabbing in a process per camera, frames handed to the reader through shared memory
(the rig file's `acquisition = "processes"`; LiveRig uses it in place of grab threads).

    child process per camera: open, configure, start; grab -> copy into a free slot of its
        ring (multiprocessing.shared_memory, `slots` frames) -> slot filled; the reader is
        woken once per frame set: by the frame that leaves every ring the reader waits for
        (`wanted`: the cameras missing from its oldest set) with a filled slot, or a second
        filled slot in one ring (a camera that stopped holds no one up)
    reader (this process): the oldest filled slot of any camera, its image a numpy view on
        the slot (no copy), held until LiveRig has given out the next frame set, then freed

A ring is a bounded drop-oldest queue of slot indices: a frame that finds no free slot
takes the oldest filled one (that frame is dropped and counted); when every slot is held by
the reader the new frame is dropped (counted). The reader's lock and wake-up are one
multiprocessing.Condition for the rig. Segments are made and unlinked by the reader
(close(), also on Ctrl-C and errors); if the reader dies, multiprocessing's resource
tracker unlinks them, and the children, seeing their parent gone, stop. The children are
spawned (no fork of a threaded reader): each imports its backend anew.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from multiprocessing import shared_memory

import numpy as np

from irtrack.cameras.backend import Grab, camera_class, now_s, wait_until
from irtrack.records.errors import ConfigError

FREE, WRITING, HELD = -1, -2, -3  # slot states; >= 0: filled, its sequence number
NONE = np.iinfo(np.int64).min  # "no timestamp / exposure" in the int64 metadata
READY_TIMEOUT_S = 60.0  # a camera's process opening its device (spawn + imports + open)
START_DELAY_S = 0.2  # the cameras' common start, after the start orders reach them


class Segment(shared_memory.SharedMemory):
    """A shared-memory segment whose mapping lives as long as any numpy view of it.

    SharedMemory.close (also run by its __del__) unmaps the segment even under numpy views
    (numpy holds the buffer's object, not an export of it), and a view read after that is a
    crash; a Segment is never closed: its mapping goes with the last view, by reference
    counting. `unlink` removes its name; `close_fd` closes the descriptor early."""

    def __del__(self):
        pass

    def close(self) -> None:
        raise RuntimeError("a Segment is unmapped with its last view; call close_fd()")

    def close_fd(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def _dtype(settings) -> np.dtype:
    return np.dtype(np.uint8 if settings.pixel_format in (None, "Mono8") else np.uint16)


class Ring:
    """One camera's slots and their state (made by the reader, attached by the child)."""

    def __init__(self, ctx, slots: int):
        self.slots = int(slots)
        self.state = ctx.Array("q", [FREE] * self.slots, lock=False)
        self.meta = ctx.Array("q", 3 * self.slots, lock=False)  # counter, camera ns, exposure
        self.host = ctx.Array("d", self.slots, lock=False)
        self.drops = ctx.Value("q", 0, lock=False)
        self.seq = ctx.Value("q", 0, lock=False)
        self.finished = ctx.Value("b", 0, lock=False)
        self.shm: Segment | None = None
        self.shape: tuple[int, int] | None = None
        self.dtype: np.dtype | None = None

    def frames(self) -> np.ndarray:
        """(slots, h, w) view on the segment."""
        return np.ndarray((self.slots, *self.shape), self.dtype, buffer=self.shm.buf)

    def attach(self, name: str, shape, dtype) -> None:
        """The child's side: the reader's segment (the reader unlinks it; the children
        share the reader's resource tracker, which unlinks it if the reader dies)."""
        self.shm = Segment(name)
        self.shm.close_fd()
        self.shape, self.dtype = tuple(shape), np.dtype(dtype)


def _claim(ring: Ring) -> int | None:
    """A slot to write (the cond held): free, else the oldest filled (dropped), else None."""
    state = ring.state
    free = [i for i in range(ring.slots) if state[i] == FREE]
    if free:
        return free[0]
    filled = [i for i in range(ring.slots) if state[i] >= 0]
    ring.drops.value += 1  # a frame is lost either way
    if not filled:
        return None
    return min(filled, key=lambda i: state[i])


def _wakes(ring: Ring, states, wanted) -> bool:
    """Does the frame just filled in `ring` wake the reader (the cond held)? states: the
    slot states of every ring of the rig; wanted: per ring, 1 if the reader waits for it."""
    if sum(1 for i in range(ring.slots) if ring.state[i] >= 0) > 1:
        return True
    return all(any(st[i] >= 0 for i in range(len(st)))
               for st, w in zip(states, wanted, strict=True) if w)


def grab_process(entry, frame_rate_hz, ring: Ring, cond, trigger, stop, conn,
                 priority: str = "normal", states=(), wanted=()) -> None:
    """The child: one camera grabbing into its ring until `stop` (or its parent is gone).
    states, wanted: every ring's slot states and the reader's wanted flags (`_wakes`)."""
    import signal

    from irtrack.cameras.backend import raise_priority

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the reader stops it (Ctrl-C goes there)
    note = raise_priority() if priority == "realtime" else None
    if note:
        conn.send(("note", note))
    parent = mp.parent_process()
    cam = None
    try:
        from irtrack.cameras.backend import CameraSettings

        cam = camera_class(entry.backend)(entry.name, entry.device)
        cam.open()
        s = entry.settings
        if s.frame_rate_hz is None:
            s = CameraSettings(**{**s.__dict__, "frame_rate_hz": frame_rate_hz})
        cam.configure(s)
        conn.send(("ready", cam.size_px, str(_dtype(s))))
        order = conn.recv()
        if order[0] != "start":
            return
        ring.attach(*conn.recv())  # the segment, made by the reader
        frames = ring.frames()
        cam.trigger_epoch_s = order[1]  # the rig's trigger runs from then on
        wait_until(order[1], READY_TIMEOUT_S, now_s)
        cam.start()
        software = s.trigger == "software" or cam.shared_trigger
        while not stop.is_set() and (parent is None or parent.is_alive()):
            if software:
                if not trigger.acquire(timeout=0.2):
                    continue
                cam.trigger()
            grab = cam.grab(timeout_s=0.2)
            if grab is None:
                if cam.finished:
                    break
                continue
            if grab.image.shape != frames.shape[1:] or grab.image.dtype != frames.dtype:
                raise ConfigError(f"{cam.where()} delivered a {grab.image.shape}"
                                  f" {grab.image.dtype} frame; its configured frames are"
                                  f" {frames.shape[1:]} {frames.dtype}")
            with cond:
                slot = _claim(ring)
                if slot is None:
                    continue
                ring.state[slot] = WRITING
            np.copyto(frames[slot], grab.image)
            with cond:
                ring.meta[3 * slot:3 * slot + 3] = [
                    grab.counter, NONE if grab.camera_time_ns is None else grab.camera_time_ns,
                    NONE if grab.exposure is None else grab.exposure]
                ring.host[slot] = grab.host_time_s
                ring.state[slot] = ring.seq.value
                ring.seq.value += 1
                if _wakes(ring, states, wanted):
                    cond.notify()
    except Exception as exc:  # noqa: BLE001 - one line to the reader
        conn.send(("error", str(exc) if isinstance(exc, ConfigError)
                   else f"camera {entry.name}: {type(exc).__name__}: {exc}"))
    finally:
        ring.finished.value = 1
        with cond:
            cond.notify_all()
        if cam is not None:
            try:
                cam.stop()
            finally:
                cam.close()


class ProcessCamera:
    """The reader's side of a camera grabbing in its own process: what LiveRig asks of a
    Camera (settings, size_px, trigger, finished, queue_drops)."""

    backend = "process"
    shared_trigger = False
    host_clock_stamps = False

    def __init__(self, entry, settings, ring: Ring, trigger, process, conn):
        self.name, self.settings, self.ring = entry.name, settings, ring
        self.entry = entry
        self.size_px: tuple[int, int] | None = None
        self._trigger, self.process, self.conn = trigger, process, conn
        self.error: str | None = None
        self.note: str | None = None

    @property
    def finished(self) -> bool:
        return bool(self.ring.finished.value) or not self.process.is_alive()

    @property
    def queue_drops(self) -> int:
        return int(self.ring.drops.value)

    def trigger(self) -> None:
        self._trigger.release()

    def poll_error(self) -> str | None:
        while self.error is None and self.conn.poll():
            kind, *rest = self.conn.recv()
            if kind == "error":
                self.error = rest[0]
            elif kind == "note":
                self.note = rest[0]
        return self.error


class ProcessRig:
    """The processes, rings and the reader's Mailbox-like `get` for a rig's cameras.

    Args: entries (rig_file.CameraEntry), frame_rate_hz, slots per ring.
    """

    def __init__(self, entries, frame_rate_hz: float, slots: int, priority: str = "normal"):
        for e in entries:
            if e.backend == "plant":
                raise ConfigError(f"camera {e.name}: backend plant renders in the reader's"
                                  " process; set acquisition = 'threads' in the rig file")
        self.ctx = mp.get_context("spawn")
        self.cond = self.ctx.Condition()
        self.stop = self.ctx.Event()
        self.cameras: dict[str, ProcessCamera] = {}
        self.segments: list[Segment] = []
        self.drops: dict[str, int] = {}  # LiveRig's Mailbox has its drops here: in the rings
        self.entries, self.frame_rate_hz, self.slots = list(entries), frame_rate_hz, slots
        self.priority = priority
        self.started = False

    def open(self) -> None:
        """Spawn every camera's process; raise ConfigError naming a camera that fails."""
        rings = [Ring(self.ctx, self.slots) for _ in self.entries]
        states = [r.state for r in rings]
        self.wanted = self.ctx.Array("b", [1] * len(rings), lock=False)
        for e, ring in zip(self.entries, rings, strict=True):
            trigger = self.ctx.Semaphore(0)
            ours, theirs = self.ctx.Pipe()
            p = self.ctx.Process(target=grab_process, name=f"grab-{e.name}", daemon=True,
                                 args=(e, self.frame_rate_hz, ring, self.cond, trigger,
                                       self.stop, theirs, self.priority, states,
                                       self.wanted))
            p.start()
            self.cameras[e.name] = ProcessCamera(e, e.settings, ring, trigger, p, ours)
            self.drops[e.name] = 0
        for cam in self.cameras.values():
            if not cam.conn.poll(READY_TIMEOUT_S):
                raise ConfigError(f"camera {cam.name}: its grab process did not open the"
                                  f" device in {READY_TIMEOUT_S:g} s")
            try:
                kind, *rest = cam.conn.recv()
                if kind == "note":
                    cam.note = rest[0]
                    kind, *rest = cam.conn.recv()
            except EOFError:
                raise ConfigError(f"camera {cam.name}: its grab process ended before it opened"
                                  " the device (a script that opens a rig with acquisition ="
                                  " 'processes' must start it under if __name__ =="
                                  " '__main__':)") from None
            if kind == "error":
                raise ConfigError(rest[0])
            size, dtype = rest
            cam.size_px = tuple(size)
            ring = cam.ring
            ring.shape, ring.dtype = (size[1], size[0]), np.dtype(dtype)
            nbytes = ring.slots * size[0] * size[1] * ring.dtype.itemsize
            ring.shm = Segment(create=True, size=nbytes)
            ring.shm.close_fd()
            self.segments.append(ring.shm)

    def start(self) -> None:
        """Start every camera at one host time (as a trigger box needs them started before
        its first trigger): START_DELAY_S from now, in the middle of a frame period."""
        period = 1.0 / self.frame_rate_hz
        at = (np.floor((now_s() + START_DELAY_S) / period) + 0.5) * period
        self.started = True
        for cam in self.cameras.values():
            cam.conn.send(("start", at))
            cam.conn.send((cam.ring.shm.name, cam.ring.shape, str(cam.ring.dtype)))

    def get(self, timeout_s: float, wanted=None) -> tuple[str, Grab] | None:
        """The oldest-received filled slot of any camera as a Grab (its image a view on the
        slot, held until `release`), or None after timeout_s; wanted: the cameras whose
        frames would complete a set (default all)."""
        with self.cond:
            found = self._oldest()
            if found is None:
                for i, name in enumerate(self.cameras):
                    self.wanted[i] = wanted is None or name in wanted
                self.cond.wait(timeout_s)
                found = self._oldest()
            if found is None:
                return None
            name, slot = found
            ring = self.cameras[name].ring
            ring.state[slot] = HELD
            counter, stamp, exposure = ring.meta[3 * slot:3 * slot + 3]
            host = ring.host[slot]
        image = ring.frames()[slot]
        return name, Grab(image, int(counter), None if stamp == NONE else int(stamp), host,
                          None if exposure == NONE else int(exposure), (name, slot))

    def _oldest(self) -> tuple[str, int] | None:
        best = None
        for name, cam in self.cameras.items():
            state, host = cam.ring.state, cam.ring.host
            for i in range(cam.ring.slots):
                if state[i] >= 0 and (best is None or host[i] < best[0]):
                    best = (host[i], name, i)
        return None if best is None else best[1:]

    def release(self, grabs) -> None:
        """Free the slots of these Grabs (their images must no longer be read)."""
        with self.cond:
            for g in grabs:
                if g.slot is not None:
                    name, slot = g.slot
                    self.cameras[name].ring.state[slot] = FREE

    def errors(self) -> list[str]:
        return [e for e in (c.poll_error() for c in self.cameras.values()) if e]

    @property
    def priority_note(self) -> str | None:
        return next((c.note for c in self.cameras.values() if c.note), None)

    def close(self) -> None:
        """Stop and join the processes, then unlink every segment (idempotent; a frame
        still held stays readable: its mapping goes with its last view)."""
        self.stop.set()
        with self.cond:
            self.cond.notify_all()
        for cam in self.cameras.values():
            if not self.started and cam.process.is_alive():
                try:  # a process waiting for its start order: none comes
                    cam.conn.send(("stop",))
                except OSError:
                    pass
        for cam in self.cameras.values():
            cam.process.join(timeout=3.0)
            if cam.process.is_alive():
                cam.process.terminate()
                cam.process.join(timeout=1.0)
        for shm in self.segments:
            shm.unlink()
        self.segments.clear()
