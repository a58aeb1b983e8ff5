"""The cameras of one trigger group grabbed in turn by one caller, a round per exposure.

Cameras on one trigger (the same hardware line, software trigger: the reader triggers them
all at once, or action commands) expose together, and their drivers buffer the frames that
are not yet taken; so one thread can take them in turn, as pypylon's multi-camera sample
does over an InstantCameraArray. A free-running camera is a group of its own.

    for group in trigger_groups(cameras):        # {name: Camera} each
        group.round(timeout_s, put)              # put([(name, Grab), ...])

A round: the lead camera's next frame (waited for up to timeout_s) and those it has ready
behind it (a caller that fell behind catches up), then from every other camera the frames
it has ready until it gave the lead's newest exposure (its frame counter, counted
from its first frame, at least the lead's); those still behind are waited for until wait_s
after the lead's frame, so that a camera that dropped a frame holds the others up no longer.
Frames go to `put` in the order taken: once at the end of the round, and before each wait
for a camera behind. When the lead is silent for timeout_s, the first other camera with a
frame leads from then on. The round decides only when frames are taken; which frame set a
frame belongs to stays the Grouper's (by trigger count or timestamp, irtrack.cameras.sync).
"""

from __future__ import annotations

import time

from irtrack.cameras.backend import Camera, Grab


def trigger_groups(cameras: dict[str, Camera], wait_s: float) -> list[TriggerGroup]:
    """The rig's cameras by trigger (configured cameras; a free-running one alone), in the
    rig's order; wait_s: how long a round waits for a camera behind [s]."""
    groups: dict = {}
    for name, cam in cameras.items():
        trigger = cam.settings.trigger
        groups.setdefault(("free", name) if trigger == "free" else trigger, {})[name] = cam
    return [TriggerGroup(g, wait_s) for g in groups.values()]


class TriggerGroup:
    """Cameras that expose together, grabbed in rounds (module docstring).

    Args: cameras {name: Camera} (started by the caller), the lead first; wait_s [s].
    """

    def __init__(self, cameras: dict[str, Camera], wait_s: float):
        self.cameras = dict(cameras)
        self.order = list(self.cameras)  # the lead first
        self.wait_s = float(wait_s)
        self.current: str | None = None  # the camera grabbed last (named in errors)
        self._first: dict[str, int] = {}

    @property
    def names(self) -> list[str]:
        return list(self.cameras)

    @property
    def finished(self) -> bool:
        """Every camera of the group played out (recorded sources)."""
        return all(c.finished for c in self.cameras.values())

    def round(self, timeout_s: float, put) -> int:
        """One round; returns the frames taken (0: none within timeout_s)."""
        names = [n for n in self.order if not self.cameras[n].finished]
        if not names:
            return 0
        lead, grab = names[0], self._grab(names[0], timeout_s)
        if grab is None:  # the lead is silent: the first other camera with a frame leads
            lead, grab = next(((n, g) for n in names[1:]
                               if (g := self._grab(n, 0.0)) is not None), (None, None))
            if grab is None:
                return 0
            self.order.remove(lead)
            self.order.insert(0, lead)
        deadline = time.perf_counter() + self.wait_s
        taken: list[tuple[str, Grab]] = [(lead, grab)]
        while (more := self._grab(lead, 0.0)) is not None:  # a caller behind: the newest
            taken.append((lead, more))
        exposure = self._count(lead, taken[-1][1])
        behind = [c for c in names if c != lead]
        n = 0
        while behind:
            behind = [c for c in behind if not self._catch_up(c, exposure, 0.0, taken)]
            left = deadline - time.perf_counter()
            if not behind or left <= 0:
                break
            put(taken)  # what came so far, before waiting for a camera behind
            n, taken = n + len(taken), []
            if self._catch_up(behind[0], exposure, left, taken):
                behind.pop(0)
        put(taken)
        return n + len(taken)

    def _catch_up(self, name: str, exposure: int, timeout_s: float, taken: list) -> bool:
        """Camera `name`'s frames into `taken` (the first waited for up to timeout_s, then
        those ready) until it gave `exposure`; True once it has."""
        while (grab := self._grab(name, timeout_s)) is not None:
            taken.append((name, grab))
            if self._count(name, grab) >= exposure:
                return True
            timeout_s = 0.0
        return False

    def _grab(self, name: str, timeout_s: float) -> Grab | None:
        self.current = name
        return self.cameras[name].grab(timeout_s)

    def _count(self, name: str, grab: Grab) -> int:
        """The frame's exposure by the camera's frame counter, from its first frame."""
        return grab.counter - self._first.setdefault(name, grab.counter)
