"""The whole wing (irtrack.closedloop.wing): spanwise references, the gust, the command's
refusals, and a short closed loop of all twelve servos on the measurement model."""

import math

import numpy as np
import pytest

from irtrack.cli.run import main
from irtrack.closedloop.wing.case import run_wing_case
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.scenario import (
    DEFAULT_TOML,
    STATION_MODULE,
    WingGust,
    WingScenario,
)
from irtrack.records.errors import ConfigError
from synthetic_data.plant import STRONG_SKIN_TOML, PlantParams

T = np.linspace(0.0, 8.0, 2001)


@pytest.mark.parametrize("shape", ["uniform", "twist", "wave", "step"])
def test_every_reference_stays_within_its_amplitude_and_moves_every_station(shape):
    """|z_ref| <= A on all 12 stations; over 8 s every station moves by more than A / 2 peak
    to peak, but twist's four mid-span ones and step's four at the root (both shapes hold the
    root at A / 2)."""
    s = WingScenario(shape=shape, amplitude_mm=3.0)
    ref = s.reference(T)
    assert ref.shape == (T.size, 12)
    assert np.abs(ref).max() <= 3.0 + 1e-12
    moving = np.ptp(ref, axis=0) > 1.5
    assert moving.sum() >= (8 if shape in ("twist", "step") else 12)


def test_the_wave_travels_along_the_span_with_the_phase_lag_per_module():
    """Module k's stations follow A sin(w t - k phi): each is module 0's, k phi / w later
    (to 1e-12 mm)."""
    s = WingScenario(shape="wave", wave_phase_rad=math.pi / 3, omega_rad_s=3.0)
    ref0 = s.reference(T)
    for station in range(12):
        k = STATION_MODULE[station]
        later = s.reference(T + k * (math.pi / 3) / 3.0)
        np.testing.assert_allclose(later[:, station], ref0[:, 0], atol=1e-12)


def test_twist_is_opposite_at_root_and_tip_and_step_holds_both_shapes():
    """twist: z_1 = -z_12 at every instant; step: S2 = A (1/2 - 3/2 x) (tip -A) held after the
    first ramp, S1 = A / 2 everywhere after the second."""
    ref = WingScenario(shape="twist").reference(T)
    np.testing.assert_allclose(ref[:, 0], -ref[:, 11], atol=1e-12)
    s = WingScenario(shape="step", amplitude_mm=3.0, step_hold_s=2.0, step_ramp_s=0.25)
    np.testing.assert_allclose(s.reference([1.0])[0, [0, 11]], [1.5, -3.0], atol=1e-12)
    np.testing.assert_allclose(s.reference([3.0])[0], 1.5, atol=1e-12)


def test_the_gust_is_off_undisturbed_and_peaks_stronger_outboard():
    """No load undisturbed; disturbed (no turbulence), at the middle of a gust the root
    station carries 0.6 gust_mm and the tip 1.0 gust_mm (each at its own sweep delay)."""
    s = WingScenario(disturbed=False)
    assert not WingGust(s, 1).load_mm(5.0).any()
    s = WingScenario(disturbed=True, gust_mm=1.0, turbulence_mm=0.0, gust_on_s=4.0,
                     gust_length_s=0.5, gust_sweep_s=0.05)
    g = WingGust(s, 1)
    assert g.load_mm(4.25)[0] == pytest.approx(0.6, abs=1e-9)
    assert g.load_mm(4.30)[11] == pytest.approx(1.0, abs=1e-9)
    assert not g.load_mm(3.9).any()


def test_the_shipped_scenario_loads_and_a_bad_one_is_refused(tmp_path):
    """whole_wing.toml loads as shipped; an unknown key and an amplitude beyond the servos'
    range are refused naming the file and the key."""
    assert WingScenario.from_toml(DEFAULT_TOML).shape == "wave"
    bad = tmp_path / "w.toml"
    bad.write_text('shapes = "wave"\n')
    with pytest.raises(ConfigError, match="w.toml.*shapes"):
        WingScenario.from_toml(bad)
    bad.write_text("amplitude_mm = 9.0\n")
    with pytest.raises(ConfigError, match="amplitude_mm"):
        WingScenario.from_toml(bad)


@pytest.mark.parametrize("argv,words", [
    (["--whole-wing", "--omega", "3"], ["--omega", "--whole-wing"]),
    (["--whole-wing", "--table", "--shape", "wave"], ["--shape", "--table"]),
    (["--whole-wing", "--controller", "imndi"], ["--controller", "multivariable"]),
    (["--shape", "wave"], ["--shape", "--whole-wing"]),
    (["--whole-wing", "--sensor", "model", "--render", "object"], ["--render", "vision"]),
])
def test_options_that_do_not_apply_are_refused_in_one_line(argv, words, one_line):
    assert main(argv) == 2
    one_line(*words)


@pytest.mark.slow
def test_the_multivariable_law_beats_ff_on_the_wave_through_the_measurement_model():
    """All twelve servos, the wave on the strong-skin plant, model sensor, seed 31 (neither
    the tuning seed nor the table's): the multivariable IM-NDI's RMS is >= 70 % below FF's
    (measured 90 %), no servo at a limit more than 5 % of the samples, nothing held."""
    params = PlantParams.from_toml(STRONG_SKIN_TOML)
    s = WingScenario(shape="wave", sensor="model", seed=31, setup_seed=31)
    ident = wing_identification(s, params)
    ff, _ = run_wing_case(s, params, ident, "ff")
    mv, _ = run_wing_case(s, params, ident, "multivariable")
    assert 100 * (ff.rms_mm - mv.rms_mm) / ff.rms_mm >= 70.0, (ff.rms_mm, mv.rms_mm)
    assert mv.at_limit_pct <= 5.0 and mv.held_pct == 0.0 and not mv.diverged
