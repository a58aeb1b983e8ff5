"""The cameras of one trigger group grabbed in turn by one caller, a round per exposure.

Cameras on one trigger (the same hardware line, software trigger: the reader triggers them
all at once, or action commands) expose together, and their drivers buffer the frames that
are not yet taken; so one thread can take them in turn, as pypylon's multi-camera sample
does over an InstantCameraArray. A free-running camera is a group of its own.

    for group in trigger_groups(cameras, wait_s, depth):   # {name: Camera}
        group.round(timeout_s, put)                        # put([(name, Grab), ...])

A round: the lead camera's next frame (waited for up to timeout_s) and those it has ready
behind it (a caller that fell behind catches up), then from every other camera the frames
it has ready until it has given the lead's newest exposure (by its frame counter, counted
from its first frame); those still behind are waited for until wait_s after the lead's
frame, so that a camera that lost a frame holds the others up no longer. A round takes at
most `depth` frames of one camera. Frames go to `put` in the order taken: at the end of the
round, and before each wait for a camera behind. When the lead is silent for timeout_s, the
first other camera with a frame leads from then on. The round decides only when frames are
taken; which frame set a frame belongs to stays the Grouper's (by trigger count or
timestamp, irtrack.cameras.sync).
"""

from __future__ import annotations

import time

from irtrack.cameras.backend import Camera


def trigger_groups(cameras: dict[str, Camera], wait_s: float,
                   depth: int) -> list[TriggerGroup]:
    """The configured cameras by trigger (a free-running one alone), in the rig's order;
    wait_s: how long a round waits for a camera behind [s]; depth: frames of one camera
    per round at most."""
    groups: dict = {}
    for name, cam in cameras.items():
        trigger = cam.settings.trigger
        groups.setdefault(("free", name) if trigger == "free" else trigger, {})[name] = cam
    return [TriggerGroup(g, wait_s, depth) for g in groups.values()]


class TriggerGroup:
    """Cameras that expose together, grabbed in rounds (module docstring).

    Args: cameras {name: Camera} (started by the caller), the lead first; wait_s [s];
    depth: frames of one camera per round at most.
    """

    def __init__(self, cameras: dict[str, Camera], wait_s: float, depth: int):
        self.cameras = dict(cameras)
        self.order = list(self.cameras)  # the lead first
        self.wait_s = float(wait_s)
        self.depth = int(depth)
        self.current: str | None = None  # the camera grabbed last (named in errors)
        self._first: dict[str, int] = {}
        self._newest: dict[str, int] = {}  # each camera's newest exposure taken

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
        lead, taken = names[0], []
        self._take(lead, None, timeout_s, taken)
        if not taken:  # the lead is silent: the first other camera with a frame leads
            for lead in names[1:]:
                self._take(lead, None, 0.0, taken)
                if taken:
                    break
            else:
                return 0
            self.order.remove(lead)
            self.order.insert(0, lead)
        deadline = time.perf_counter() + self.wait_s
        exposure = self._newest[lead]
        behind = [c for c in names if c != lead]
        n = 0
        while behind:
            behind = [c for c in behind if not self._take(c, exposure, 0.0, taken)]
            left = deadline - time.perf_counter()
            if not behind or left <= 0:
                break
            put(taken)  # what came so far, before waiting for a camera behind
            n, taken = n + len(taken), []
            if self._take(behind[0], exposure, left, taken):
                behind.pop(0)
        put(taken)
        return n + len(taken)

    def _take(self, name: str, exposure: int | None, timeout_s: float, taken: list) -> bool:
        """Camera `name`'s frames into `taken` (the first waited for up to timeout_s, then
        those ready, `depth` at most) until it has given `exposure` (None: all it has
        ready); True once it has."""
        for _ in range(self.depth):
            if exposure is not None and self._newest.get(name, -1) >= exposure:
                return True
            self.current = name
            grab = self.cameras[name].grab(timeout_s)
            if grab is None:
                break
            taken.append((name, grab))
            first = self._first.setdefault(name, grab.counter)
            self._newest[name] = max(self._newest.get(name, -1), grab.counter - first)
            timeout_s = 0.0
        return exposure is not None and self._newest.get(name, -1) >= exposure
