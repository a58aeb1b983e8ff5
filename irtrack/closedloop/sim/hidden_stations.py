"""A sensor whose samples leave some stations unmeasured for a while: the LEDs of a module
hidden (a lost camera that alone saw them, an occluder), as the controller receives it.

``HiddenStations(inner, stations, t0_s, t1_s)`` forwards every sample of ``inner`` (a sensor
of closedloop.sim.loop: ``observe(frame, t_mid_s, z_true_mm) -> SensorSample``) with the
given stations' z NaN for exposure midpoints in [t0_s, t1_s); the rest is ``inner``'s.
"""

from __future__ import annotations

import numpy as np

from irtrack.closedloop.sim.loop import SensorSample


class HiddenStations:
    """``inner``'s samples with ``stations`` (indices into z, 0..11) NaN over [t0_s, t1_s) s."""

    def __init__(self, inner, stations, t0_s: float, t1_s: float) -> None:
        self.inner, self.stations, self.t0_s, self.t1_s = inner, list(stations), t0_s, t1_s

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def observe(self, frame, t_mid_s, z_true_mm) -> SensorSample:
        s = self.inner.observe(frame, t_mid_s, z_true_mm)
        if not self.t0_s <= t_mid_s < self.t1_s:
            return s
        z = s.z_mm.copy()
        z[self.stations] = np.nan
        return SensorSample(z, s.processing_s)
