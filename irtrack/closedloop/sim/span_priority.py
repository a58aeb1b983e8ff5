"""Real-time scheduling of the span a host times, images -> z (SpanPriority).

On a loaded machine the slow spans are those another process's time slice lands in: their
wall time far above their CPU time. A thread at SCHED_FIFO is not preempted by processes of
normal priority, so its span measures the pipeline, not the machine's load.
"""

from __future__ import annotations

import os

from irtrack.records.errors import ConfigError

SPAN_PRIORITY = 1  # SCHED_FIFO priority of the span images -> z (the lowest real-time one)


class SpanPriority:
    """Real-time scheduling of the calling thread for the span images -> z: SCHED_FIFO at
    `priority` between `enter` and `leave` (no process of normal priority takes its CPU
    there; the kernel's real-time throttling, by default, keeps 5 % of each second for
    them), its normal policy (and nice value) outside. Tried once on construction; `label`
    says what holds: the policy, or why the thread keeps its own (priority None, a thread
    not under the normal policy, no permission: CAP_SYS_NICE or RLIMIT_RTPRIO, no such call
    on this system)."""

    def __init__(self, priority: int | None = SPAN_PRIORITY):
        self.active = False
        if priority is None:
            self.label = "normal (span priority off)"
        elif not hasattr(os, "sched_setscheduler"):
            self.label = "normal (no sched_setscheduler on this system)"
        elif os.sched_getscheduler(0) != os.SCHED_OTHER:
            self.label = "the thread's own (not the normal policy)"
        else:
            lo = os.sched_get_priority_min(os.SCHED_FIFO)
            hi = os.sched_get_priority_max(os.SCHED_FIFO)
            if int(priority) != priority or not lo <= priority <= hi:
                raise ConfigError(f"span priority {priority!r}: expected an int from {lo} to"
                                  f" {hi} (SCHED_FIFO), or None for the thread's own")
            self._fifo, self._normal = os.sched_param(int(priority)), os.sched_param(0)
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, self._fifo)
            except OSError as exc:
                self.label = f"normal (SCHED_FIFO refused: {exc.strerror})"
            else:
                os.sched_setscheduler(0, os.SCHED_OTHER, self._normal)
                self.active = True
                self.label = f"SCHED_FIFO {priority} from images to z"

    def enter(self) -> None:
        if self.active:
            os.sched_setscheduler(0, os.SCHED_FIFO, self._fifo)

    def leave(self) -> None:
        if self.active:
            os.sched_setscheduler(0, os.SCHED_OTHER, self._normal)
