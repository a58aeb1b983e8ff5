"""Decentralised control of a wing: one controller per module, each on its own stations.

``Decentralised`` steps n independent controllers (e.g. the single-module IM-NDI law of
controller.horizon, six times): controller k reads the entries ``outputs[k]`` of the
measurement (its tracked stations first, then any extra stations it only measures), the
entries ``tracked[k]`` of the reference and of its preview, and drives the servos
``inputs[k]``. What the neighbours do reaches a module only through its measurements: the
coupling is a disturbance to each loop. A module whose stations are missing coasts or holds
by its own rule (controller.base) while the others go on.

Interface: ``step(y (n_y,) mm, y_ref (p,) mm, ref_preview (H+1, p) | None) -> u (m,) deg``.
"""

from __future__ import annotations

import numpy as np

from controller.errors import ControllerError


class Decentralised:
    """Independent controllers side by side (see the module docstring). outputs, tracked,
    inputs: per controller, index tuples into y, y_ref and u."""

    def __init__(self, controllers: list, outputs: list[tuple[int, ...]],
                 tracked: list[tuple[int, ...]], inputs: list[tuple[int, ...]]) -> None:
        if not len(controllers) == len(outputs) == len(tracked) == len(inputs):
            raise ControllerError(
                f"need one outputs, tracked and inputs tuple per controller, found"
                f" {len(controllers)}, {len(outputs)}, {len(tracked)}, {len(inputs)}")
        self.controllers = list(controllers)
        self.outputs = [np.asarray(o, dtype=int) for o in outputs]
        self.tracked = [np.asarray(t, dtype=int) for t in tracked]
        self.inputs = [np.asarray(i, dtype=int) for i in inputs]
        self.p = sum(len(t) for t in self.tracked)
        self.m = sum(len(i) for i in self.inputs)
        self.preview_steps = max(int(getattr(c, "preview_steps", 0)) for c in controllers)
        self.u = np.zeros(self.m)
        self.last_eps = np.full(self.p, np.nan)

    @property
    def held(self) -> bool:
        """True when every controller held its command at the last step."""
        return all(c.held for c in self.controllers)

    @property
    def n_held(self) -> int:
        return sum(int(getattr(c, "n_held", 0)) for c in self.controllers)

    def step(self, y, y_ref, ref_preview=None) -> np.ndarray:
        y, y_ref = np.asarray(y, dtype=float), np.asarray(y_ref, dtype=float)
        for ctrl, out, tr, inp in zip(self.controllers, self.outputs, self.tracked,
                                      self.inputs, strict=True):
            preview = None if ref_preview is None else ref_preview[:, tr]
            self.u[inp] = ctrl.step(y[out], y_ref[tr], preview)
            eps = getattr(ctrl, "last_eps", None)
            self.last_eps[tr] = np.nan if eps is None else np.asarray(eps)[: len(tr)]
        return self.u.copy()
