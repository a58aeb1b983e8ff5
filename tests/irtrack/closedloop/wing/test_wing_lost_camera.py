"""The whole wing with a module's stations lost for 2 s mid-run (a camera lost that hid its
LEDs), on the measurement model: the hidden module is held, the others stay in closed loop."""

import numpy as np
import pytest

from irtrack.closedloop.experiments.factories import SENSORS
from irtrack.closedloop.sim.loop import SensorSample
from irtrack.closedloop.wing.case import run_wing_case
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.scenario import WingScenario
from synthetic_data.plant import STRONG_SKIN_TOML, PlantParams

HIDDEN = (4, 5)  # module 2's stations
LOST_S = (7.0, 9.0)


class Hiding:
    """A sensor whose samples have ``stations`` NaN (not measured) over [t0, t1) s."""

    def __init__(self, inner, stations, t0_s: float, t1_s: float) -> None:
        self.inner, self.stations, self.t0_s, self.t1_s = inner, list(stations), t0_s, t1_s
        self.frame_rate_hz = inner.frame_rate_hz

    def observe(self, frame, t_mid_s, z_true_mm):
        s = self.inner.observe(frame, t_mid_s, z_true_mm)
        if not self.t0_s <= t_mid_s < self.t1_s:
            return s
        z = s.z_mm.copy()
        z[self.stations] = np.nan
        return SensorSample(z, s.processing_s)


@pytest.mark.slow
def test_a_module_hidden_for_2_s_is_held_and_the_stations_still_seen_keep_their_error():
    """Wave, strong-skin plant, seed 31: module 2 unseen over 7-9 s. Its servos keep their
    command exactly from the first sample unseen until it is seen again, while the others
    move (> 10 deg peak to peak); no run diverges. Per-station RMS over the steady window
    against the same run without the loss: every station still seen within 1.5 x (measured
    at most 1.11 x, station 2, and 1.05 x at station 3 next to the hidden module, which its
    frozen shape pulls through the skin's 40 % coupling)."""
    params = PlantParams.from_toml(STRONG_SKIN_TOML)
    s = WingScenario(shape="wave", sensor="model", seed=31, setup_seed=31)
    ident = wing_identification(s, params)
    clean, _ = run_wing_case(s, params, ident, "multivariable")
    lost, result = run_wing_case(s, params, ident, "multivariable",
                                 sensor=Hiding(SENSORS["model"](s, params), HIDDEN, *LOST_S))
    assert not clean.diverged and not lost.diverged
    held = (result.t_s > LOST_S[0] + 0.05) & (result.t_s < LOST_S[1])
    assert np.ptp(result.u_deg[held][:, HIDDEN], axis=0).max() == 0.0
    others = [i for i in range(12) if i not in HIDDEN]
    assert np.ptp(result.u_deg[held][:, others], axis=0).min() > 10.0
    ratio = np.array(lost.rms_per_station_mm) / np.array(clean.rms_per_station_mm)
    assert ratio[others].max() <= 1.5, ratio
