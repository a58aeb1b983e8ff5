"""Frames of several cameras grouped into frame sets, never by arrival order.

Each Grab gets a key, the frame set it belongs to:
  - "counter": the camera's frame counter minus its first one (hardware or software
    trigger: every camera counts the same triggers; the cameras must be started before the
    first trigger, as with a trigger box);
  - "timestamp": round((t - t_ref) / period), t the frame's time on the host clock
    (ClockMap), t_ref the first frame's; a frame further than tolerance x period from its
    set's time is refused and counted (`off_time`).
Frames of one camera arrive in order; cameras may arrive in any order. A set is given out
when every camera delivered it or went past it (optionally by a
reorder window of sets), or when it waited `max_wait_s` of host time,
or when more than `max_pending` sets wait; its missing views are counted per camera
(`missing`), and a frame that comes for a set already given out is counted `late`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from irtrack.cameras.backend import Grab


@dataclass
class FrameSet:
    """One frame set: key (the set index from 0), the Grabs of the cameras that delivered it,
    and the names of those that did not."""

    key: int
    grabs: dict[str, Grab]
    missing: list[str]

    @property
    def images(self) -> dict:
        return {c: g.image for c, g in self.grabs.items()}


@dataclass
class CameraCounts:
    """Per-camera sync figures: frames in sets, missing views, late / off-time / repeated
    frames refused, queue drops (set by the acquisition), and clock figures."""

    frames: int = 0
    missing: int = 0
    late: int = 0
    off_time: int = 0
    repeated: int = 0
    queue_drops: int = 0
    host_times: list = field(default_factory=list, repr=False)

    def as_dict(self, period_s: float, clock: ClockMap | None, name: str) -> dict:
        t = np.asarray(self.host_times)
        d = np.diff(t) if len(t) > 2 else np.zeros(0)
        rate = float(1.0 / np.mean(d)) if len(d) and np.mean(d) > 0 else float("nan")
        doc = {"frames": self.frames, "drops": self.missing, "late": self.late,
               "off_time": self.off_time, "repeated": self.repeated,
               "queue_drops": self.queue_drops, "rate_hz": rate,
               "receive_jitter_ms": float(np.std(d - period_s) * 1e3) if len(d) else None}
        if clock is not None:
            doc.update(clock.report(name))
        return doc


class ClockMap:
    """Camera timestamps -> host clock.

    ptp: the cameras' clocks are one (PTP) clock: one offset for the rig; else an offset per
    camera. The offset is the running minimum of host receive time - camera time (the
    fastest delivery); `report` gives the spread of the rest (receive latency jitter).
    Cameras without timestamps are mapped by their host receive time.
    """

    def __init__(self, ptp: bool = False):
        self.ptp = ptp
        self.offset: dict[str, float] = {}
        self.residual: dict[str, list] = {}

    def host_time(self, camera: str, grab: Grab) -> float:
        """The frame's exposure on the host clock [s]."""
        if grab.camera_time_ns is None:
            self.residual.setdefault(camera, [])
            return grab.host_time_s
        cam_s = grab.camera_time_ns * 1e-9
        key = "rig" if self.ptp else camera
        lag = grab.host_time_s - cam_s
        self.offset[key] = min(self.offset.get(key, lag), lag)
        self.residual.setdefault(camera, []).append(lag)
        return cam_s + self.offset[key]

    def report(self, camera: str) -> dict:
        lags = self.residual.get(camera, [])
        if not lags:
            return {"clock": "host receive time"}
        key = "rig" if self.ptp else camera
        spread = np.asarray(lags) - self.offset[key]
        return {"clock": "ptp" if self.ptp else "camera",
                "latency_ms_p50": float(np.median(spread) * 1e3),
                "latency_jitter_ms": float(np.std(spread) * 1e3)}


class Grouper:
    """Grabs of `cameras` -> FrameSets in key order (see the module docstring).

    Args: cameras (names); period_s: frame period [s]; mode: "counter" or "timestamp";
    tolerance: timestamp mode, fraction of the period; max_wait_s: host time a set waits for
    a missing view; max_pending: sets held at most; ptp: the camera clocks are one PTP clock;
    reorder_sets: a camera has gone past set k only once it delivered set k + 1 +
    reorder_sets (for a network that may reorder one camera's frames, e.g. UDP);
    on_refused(grab): called with each grab not taken (late, off time, repeated).
    """

    def __init__(self, cameras, period_s: float, mode: str = "counter",
                 tolerance: float = 0.25, max_wait_s: float = 1.0, max_pending: int = 16,
                 ptp: bool = False, reorder_sets: int = 0, on_refused=None):
        self.cameras = list(cameras)
        self.reorder_sets = int(reorder_sets)
        self.period_s = float(period_s)
        self.mode = mode
        self.tolerance = float(tolerance)
        self.max_wait_s = float(max_wait_s)
        self.max_pending = int(max_pending)
        self.clock = ClockMap(ptp)
        self.counts = {c: CameraCounts() for c in self.cameras}
        self._first: dict[str, int] = {}
        self._t_ref: float | None = None
        self._last_key = dict.fromkeys(self.cameras, None)
        self._pending: dict[int, dict[str, Grab]] = {}
        self._since: dict[int, float] = {}  # host time the set's first frame came
        self._now = -np.inf
        self.next_key = 0  # sets below it were given out
        self.on_refused = on_refused

    def key(self, camera: str, grab: Grab) -> int | None:
        """The set of a grab, or None when it is too far from any set's time."""
        if self.mode == "counter":
            first = self._first.setdefault(camera, grab.counter)
            return int(grab.counter - first)
        t = self.clock.host_time(camera, grab)
        if self._t_ref is None:
            self._t_ref = t
        x = (t - self._t_ref) / self.period_s
        k = int(np.round(x))
        return k if abs(x - k) <= self.tolerance else None

    def add(self, camera: str, grab: Grab) -> list[FrameSet]:
        """Take one grab; returns the sets it completed or forced out (key order)."""
        counts = self.counts[camera]
        k = self.key(camera, grab)
        self._now = max(self._now, grab.host_time_s)
        if k is None or k < self.next_key or camera in self._pending.get(k, {}):
            if k is None:
                counts.off_time += 1
            elif k < self.next_key:
                counts.late += 1
            else:
                counts.repeated += 1
            if self.on_refused is not None:
                self.on_refused(grab)
        else:
            self._pending.setdefault(k, {})[camera] = grab
            self._since.setdefault(k, grab.host_time_s)
            last = self._last_key[camera]
            self._last_key[camera] = k if last is None else max(last, k)
        return self._ready()

    def tick(self, now_s: float) -> list[FrameSet]:
        """Sets given up by the host clock alone (no frame came for a while)."""
        self._now = max(self._now, now_s)
        return self._ready()

    def flush(self) -> list[FrameSet]:
        """Every set still waiting (at the end of a run)."""
        out = []
        while self._pending:
            out.append(self._emit(min(self._pending)))
        return out

    def _ready(self) -> list[FrameSet]:
        out = []
        while self._pending:
            k = min(self._pending)
            have = self._pending[k]
            done = len(have) == len(self.cameras) or all(
                c in have or (self._last_key[c] is not None
                              and self._last_key[c] > k + self.reorder_sets)
                for c in self.cameras)
            if not (done or self._now - self._since[k] > self.max_wait_s
                    or len(self._pending) > self.max_pending):
                break
            out.append(self._emit(k))
        return out

    def _emit(self, k: int) -> FrameSet:
        have = self._pending.pop(k)
        self._since.pop(k)
        # sets that no camera delivered at all: every view missing
        for _ in range(self.next_key, k):
            for c in self.cameras:
                self.counts[c].missing += 1
        self.next_key = k + 1
        missing = [c for c in self.cameras if c not in have]
        for c in missing:
            self.counts[c].missing += 1
        for c, g in have.items():
            self.counts[c].frames += 1
            self.counts[c].host_times.append(g.host_time_s)
        return FrameSet(k, have, missing)

    def wanted(self) -> list[str]:
        """The cameras whose next frames may complete a set: those missing from the oldest
        set waiting (every camera when none waits)."""
        if not self._pending:
            return list(self.cameras)
        have = self._pending[min(self._pending)]
        return [c for c in self.cameras if c not in have]

    @property
    def waiting(self) -> int:
        """Sets held, waiting for views."""
        return len(self._pending)

    def report(self) -> dict:
        """Per camera: frames, drops (views missing from sets), late, off-time, rate, clock."""
        return {c: self.counts[c].as_dict(self.period_s, self.clock, c) for c in self.cameras}
