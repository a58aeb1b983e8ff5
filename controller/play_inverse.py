"""A backlash inverse on the estimated state of the play, with hysteresis against chatter.

``PlayInverse`` wraps any controller whose command u (m,) deg is the angle the linkage should
be at (the output side of the play). It keeps b, the estimated output of each servo's play
(where the linkage was last pushed to), and the side of the play in contact:

- u beyond b on the side in contact: the servo pushes on, u_servo = u + s width / 2 (s = +1
  up, -1 down), b = u;
- u back from b by more than ``threshold_deg``: the servo crosses the play at once,
  u_servo = u - s width / 2, s flips, b = u;
- otherwise (a reversal of at most threshold_deg, e.g. noise or a small correction): the
  servo command is held, the linkage stays where it is.

With ``retreat_keep`` r < 1, each held sample pulls the inner command back towards b,
u <- b + r (u - b), and tells the inner law so (its ``revise_command``: its next increment
starts there and its model records it). This is anti-windup for the play: while the linkage
is held the law sees no response to its increments, so with r = 1 it integrates the
measurement noise until the sum passes the threshold and the servo crosses the play (6 deg,
twice that with the overdrive) and back a few times a second on a held shape; with r < 1 the
noise's sum stays bounded (std sigma / sqrt(1 - r^2) for increments of std sigma) while a
lasting demand still passes the threshold (its sum tends to d / (1 - r)).

With ``overdrive`` g > 1, the sample of a crossing (s flips) overshoots the jump by
(g - 1) x width x clip((|du| - threshold_deg) / ``overdrive_full_deg``, 0, 1), du the inner
command's increment on that sample, for that sample only (the next sample, held or not,
starts from the command without it): the servo, a 6 Hz second-order lag behind the command,
crosses the play sooner instead of arriving 0.05-0.1 s late where the law must come back
fast (a gust, increments of 1-2 deg per sample), while crossings on increments about the
threshold's size (noise, the slow reversals at a reference's extremes) get little or none of
it (overdrive_full_deg 0: always all).

Where the reference holds still, crossings on noise cost the most for the least: with
``still_mm`` s > 0, servo j counts as still while the previewed reference of station j (the
``ref_preview`` column j: one column per servo) moves by less than s over the preview
(math.inf: always; without a preview: never) and, with ``still_error_mm`` e finite, while
every station's error |y_i - y_ref_i| (the first m measured, one per servo) is below e: a
disturbance such as a gust reaches the whole span at once and puts the servos back to the
plain inverse from its onset. There a push on the side in contact needs u beyond b by more
than ``still_deadband_deg`` d (then b = u: the linkage catches up at once; smaller ones are
held like small reversals and pulled back by retreat_keep), and a reversal more than
``still_threshold_deg`` (default: threshold_deg). Pushes on noise then no longer ratchet the
linkage forward on a held shape, and the law's small corrections no longer cross the play
back and forth (a limit cycle of about 0.25 mm through the 6 deg play after each change of
the whole wing's step shape).

This is the classical inverse of the play operator (Tao and Kokotovic), given hysteresis: it
follows the command continuously in the direction of motion and jumps only on a reversal
larger than the threshold; controller.baselines.BacklashInverse instead switches on the
direction the law plans, confirmed over samples, and needs a smaller width than the play's to
keep the jumps its misread reversals cause harmless. width_deg (m,) or scalar: the width the
inverse jumps, deg (e.g. a fraction of ``estimate_backlash_width``). The servo command is held
to the inner controller's range; attributes not defined here are forwarded to it; retreat_keep
< 1 needs an inner law with ``revise_command`` (controller.horizon).
"""

from __future__ import annotations

import math

import numpy as np

from controller.base import Controller
from controller.errors import ControllerError
from controller.play_kernel import overdrive_kick, play_update, still_servos


class PlayInverse:
    """Backlash inverse on the estimated play state (module docstring)."""

    def __init__(self, inner: Controller, width_deg, threshold_deg: float = 0.5,
                 overdrive: float = 1.0, overdrive_full_deg: float = 0.0,
                 retreat_keep: float = 1.0, still_mm: float = 0.0,
                 still_deadband_deg: float = 0.0, still_threshold_deg: float | None = None,
                 still_error_mm: float = math.inf) -> None:
        self.inner = inner
        self.half_deg = 0.5 * np.broadcast_to(np.asarray(width_deg, float), (inner.m,)).copy()
        if np.any(self.half_deg < 0) or not threshold_deg >= 0:
            raise ControllerError(f"backlash width and threshold must be >= 0, found "
                                  f"{width_deg}, {threshold_deg}")
        if not (1.0 <= overdrive < 10.0 and overdrive_full_deg >= 0):
            raise ControllerError(f"backlash overdrive must be in [1, 10) (1: none) and its full"
                                  f" increment >= 0, found {overdrive}, {overdrive_full_deg}")
        if not 0.0 <= retreat_keep <= 1.0:
            raise ControllerError(f"backlash retreat_keep must be in [0, 1] (1: none), found"
                                  f" {retreat_keep}")
        if retreat_keep < 1.0 and not hasattr(inner, "revise_command"):
            raise ControllerError("backlash retreat_keep < 1 needs a law that takes a revised"
                                  " command (revise_command): use 1 with this controller")
        still_threshold_deg = threshold_deg if still_threshold_deg is None else still_threshold_deg
        if not (still_mm >= 0 and still_deadband_deg >= 0 and still_threshold_deg >= 0
                and still_error_mm > 0):
            raise ControllerError(f"backlash still_mm, still_deadband_deg, still_threshold_deg"
                                  f" must be >= 0 and still_error_mm > 0, found {still_mm},"
                                  f" {still_deadband_deg}, {still_threshold_deg},"
                                  f" {still_error_mm}")
        self.still_mm, self.still_deadband_deg = float(still_mm), float(still_deadband_deg)
        self.still_threshold_deg = float(still_threshold_deg)
        self.still_error_mm = float(still_error_mm)
        self.retreat_keep = float(retreat_keep)
        self.threshold_deg = float(threshold_deg)
        self.overdrive, self.overdrive_full_deg = float(overdrive), float(overdrive_full_deg)
        self._u_prev: np.ndarray | None = None  # the inner command on the last sample, deg
        self.side = np.zeros(inner.m)  # side of the play in contact: +1 up, -1 down, 0 unknown
        self.b_deg: np.ndarray | None = None  # estimated output of the play, deg
        self._last_out: np.ndarray | None = None

    def __getattr__(self, name):
        return getattr(self.inner, name)

    @property
    def compensation_deg(self) -> np.ndarray:
        """The offset the inverse adds to the command now, deg (m,)."""
        return self.half_deg * self.side

    def step(self, y, y_ref, ref_preview=None) -> np.ndarray:
        u = self.inner.step(y, y_ref, ref_preview)
        if self.inner.held and self._last_out is not None:
            return self._last_out.copy()  # missing measurement: hold the servo command too
        if self.b_deg is None:
            self.b_deg = u.copy()
        du = np.zeros_like(u) if self._u_prev is None else u - self._u_prev
        self._u_prev = u.copy()
        m = u.shape[0]
        moved, crossed = np.empty(m, dtype=np.bool_), np.empty(m, dtype=np.bool_)
        revised = np.empty(m)
        has_last = self._last_out is not None
        if not has_last:
            self._last_out = np.empty(m)
        lim = self.inner.limits
        play_update(u, self.b_deg, self.side, self._last_out, has_last,
                    self.still(y, y_ref, ref_preview), self.still_deadband_deg,
                    self.still_threshold_deg, self.threshold_deg, self.half_deg,
                    float(lim.u_min_deg), float(lim.u_max_deg), self.retreat_keep, moved,
                    crossed, revised)
        if self.retreat_keep < 1.0 and not moved.all():
            self.inner.revise_command(revised)
            self._u_prev = revised
        if self.overdrive > 1.0 and crossed.any():
            out = np.empty(m)
            overdrive_kick(self._last_out, du, self.half_deg, self.side, crossed,
                           self.overdrive, self.threshold_deg, self.overdrive_full_deg,
                           float(lim.u_min_deg), float(lim.u_max_deg), out)
            return out
        return self._last_out.copy()

    def still(self, y, y_ref, ref_preview) -> np.ndarray:
        """(m,) bool: the servos whose station's previewed reference holds still now, while
        every station's error is small (module docstring)."""
        m = self.inner.m
        if self.still_mm == 0:
            return np.zeros(m, dtype=bool)
        preview = np.empty((1, m))  # not read with still_mm infinite
        if math.isfinite(self.still_mm):
            if ref_preview is None:
                return np.zeros(m, dtype=bool)
            preview = np.asarray(ref_preview, dtype=float)
            if preview.ndim != 2 or preview.shape[1] != m or preview.shape[0] == 0:
                raise ControllerError(f"backlash still_mm needs a reference preview with one"
                                      f" column per servo ({m}), found shape {preview.shape}")
        out = np.empty(m, dtype=bool)
        still_servos(preview, np.asarray(y, dtype=float)[:m], np.asarray(y_ref, dtype=float)[:m],
                     self.still_mm, self.still_error_mm, out)
        return out

    @property
    def max_step_deg(self) -> float:
        """Bound on the servo command's change per sample, deg: the inner controller's rate
        limit, the largest threshold or dead band (the command's drift while held) and one
        crossing of the play with its overdrive."""
        return (self.inner.limits.du_max_deg + max(self.threshold_deg, self.still_threshold_deg,
                                                   self.still_deadband_deg)
                + 2.0 * self.overdrive * float(self.half_deg.max()))
