"""The whole wing with a module's stations lost for 2 s mid-run (a camera lost that hid its
LEDs), on the measurement model: the hidden module is held, the others stay in closed loop."""

import numpy as np
import pytest

from irtrack.closedloop.experiments.factories import SENSORS
from irtrack.closedloop.sim.hidden_stations import HiddenStations
from irtrack.closedloop.wing.case import run_wing_case
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.scenario import WingScenario
from synthetic_data.plant import STRONG_SKIN_TOML, PlantParams

HIDDEN = (4, 5)  # module 2's stations
LOST_S = (7.0, 9.0)


@pytest.mark.slow
def test_a_module_hidden_for_2_s_is_held_and_the_stations_still_seen_keep_their_error():
    """Wave, strong-skin plant, seed 31: module 2 unseen over 7-9 s. Its servos keep their
    command exactly from the first sample unseen until it is seen again, while the others
    move (> 10 deg peak to peak); no run diverges. Per-station RMS over the steady window
    against the same run without the loss: every station still seen within 1.5 x (measured
    at most 1.13 x, station 2, with the module taken back over 0.5 s or at once)."""
    params = PlantParams.from_toml(STRONG_SKIN_TOML)
    s = WingScenario(shape="wave", sensor="model", seed=31, setup_seed=31)
    ident = wing_identification(s, params)
    clean, _ = run_wing_case(s, params, ident, "multivariable")
    sensor = HiddenStations(SENSORS["model"](s, params), HIDDEN, *LOST_S)
    lost, result = run_wing_case(s, params, ident, "multivariable", sensor=sensor)
    assert not clean.diverged and not lost.diverged
    held = (result.t_s > LOST_S[0] + 0.05) & (result.t_s < LOST_S[1])
    assert np.ptp(result.u_deg[held][:, HIDDEN], axis=0).max() == 0.0
    others = [i for i in range(12) if i not in HIDDEN]
    assert np.ptp(result.u_deg[held][:, others], axis=0).min() > 10.0
    ratio = np.array(lost.rms_per_station_mm) / np.array(clean.rms_per_station_mm)
    assert ratio[others].max() <= 1.5, ratio


@pytest.mark.slow
def test_a_module_held_over_a_change_of_shape_is_taken_back_gently():
    """Step, calm, strong-skin plant, seed 33: the tip module (stations 10, 11) unseen over
    7-9 s, across the change of shape at 8 s. Seen again, it is 1-2 mm from its new shape;
    taken back over 0.5 s (module_return_samples 30, the default) every station still seen
    stays within 1.5 x its RMS without the loss (measured 1.25 x); caught up at once
    (module_return_samples 0) the return's pull through the skin takes the worst to 1.57 x
    (asserted: at least 0.2 above the gentle return's)."""
    params = PlantParams.from_toml(STRONG_SKIN_TOML)
    s = WingScenario(shape="step", sensor="model", seed=33, setup_seed=33)
    ident = wing_identification(s, params)
    hidden, others = (10, 11), list(range(10))
    clean, _ = run_wing_case(s, params, ident, "multivariable")
    worst = {}
    for samples in (30, 0):
        lost, result = run_wing_case(
            s, params, ident, "multivariable", options={"module_return_samples": samples},
            sensor=HiddenStations(SENSORS["model"](s, params), hidden, *LOST_S))
        held = (result.t_s > LOST_S[0] + 0.05) & (result.t_s < LOST_S[1])
        assert np.ptp(result.u_deg[held][:, hidden], axis=0).max() == 0.0
        ratio = np.array(lost.rms_per_station_mm) / np.array(clean.rms_per_station_mm)
        worst[samples] = ratio[others].max()
    assert worst[30] <= 1.5 and worst[0] >= worst[30] + 0.2, worst
