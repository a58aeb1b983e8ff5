"""The morphing-module plant (synthetic_data.plant): parameters, servo, backlash, kinematics,
coupling, and the credibility check: the static FF baseline reproduces the paper's FF row."""

import numpy as np
import pytest

from controller import FeedForward, estimate_backlash_width, fit_static_map
from irtrack.records.errors import ConfigError
from synthetic_data.plant import (
    DEFAULT_TOML,
    MorphingPlant,
    PlantParams,
    hysteresis_sweep,
    kinematic_matrix,
    static_sweep,
)


def test_toml_defaults_match_dataclass_defaults():
    assert PlantParams.from_toml(DEFAULT_TOML) == PlantParams()


def test_typo_in_toml_names_the_key(tmp_path):
    bad = tmp_path / "plant.toml"
    bad.write_text("[servo]\nnatural_frequncy_hz = 6.0\n")
    with pytest.raises(ConfigError, match="natural_frequncy_hz"):
        PlantParams.from_toml(bad)
    bad.write_text("[servos]\nnatural_frequency_hz = 6.0\n")
    with pytest.raises(ConfigError, match=r"\[servos\]"):
        PlantParams.from_toml(bad)
    with pytest.raises(ConfigError, match="rate_hz"):
        PlantParams(rate_hz=500.0)
    with pytest.raises(ConfigError, match="unknown plant parameter 'gain'"):
        PlantParams.from_toml(DEFAULT_TOML, gain=1.0)
    with pytest.raises(ConfigError, match=r"plant file .*missing\.toml does not exist"):
        PlantParams.from_toml(tmp_path / "missing.toml")
    bad.write_text("[servo\n")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        PlantParams.from_toml(bad)


def test_static_map_from_sweep_recovers_kinematics():
    """Static sweep of module 2 (forward then reverse raster, 50 points): the fitted 2x2 map is
    within 7 % of the kinematic gain 0.2 mm/deg with ~20 % off-diagonal (measured diag 0.188,
    off-diag 0.038: backlash and stiffening bend the fit a little); offset < 0.05 mm."""
    u, z = static_sweep()
    k, c = fit_static_map(u, z)
    assert np.allclose(np.diag(k), 0.2, rtol=0.07)
    assert np.allclose(k[0, 1] / k[0, 0], 0.2, atol=0.02)
    assert np.all(np.abs(c) < 0.05)


def test_backlash_width_estimated_from_up_down_staircase():
    """6 deg of play plus a 0.2 deg servo deadband on each side: estimated 6.3 deg."""
    params = PlantParams()
    k, _ = fit_static_map(*static_sweep(params))
    width = estimate_backlash_width(*hysteresis_sweep(params), k)
    assert np.all((width > 6.0) & (width < 6.7))
    no_play = PlantParams(backlash_width_deg=0.0, servo_deadband_deg=0.0)
    width0 = estimate_backlash_width(*hysteresis_sweep(no_play), k)
    assert np.all(np.abs(width0) < 0.1)


def test_servo_rate_limit_and_saturation():
    plant = MorphingPlant()
    u = np.zeros(12)
    u[0] = 50.0  # beyond the +-30 deg limit
    angles = []
    for _ in range(300):
        plant.advance(u, 1)
        angles.append(plant.angle_deg[0])
    rate = np.diff(angles) / plant.h
    assert np.max(rate) <= 400.0 + 1e-9
    assert max(angles) <= 30.0 + 1e-12
    assert angles[-1] == pytest.approx(30.0, abs=0.3)


def test_servo_small_step_is_second_order_at_6_hz():
    """2 deg step (below the rate limit): 10-90 % rise ~ 1.8/wn = 48 ms for a 6 Hz, 0.7 servo;
    measured 48 ms (the deadband stops it 0.2 deg short)."""
    plant = MorphingPlant(PlantParams(servo_deadband_deg=0.0))
    u = np.zeros(12)
    u[3] = 2.0
    a = []
    for _ in range(int(0.3 / plant.h)):
        plant.advance(u, 1)
        a.append(plant.angle_deg[3])
    a = np.array(a)
    t10 = np.argmax(a >= 0.2) * plant.h
    t90 = np.argmax(a >= 1.8) * plant.h
    assert 0.035 < t90 - t10 < 0.065
    assert a.max() < 2.2  # damping 0.7: ~5 % overshoot at most


def test_neighbour_coupling_through_the_skin():
    """Module 1 alone moves: station 3 (0-based 2) follows with 0.15 x station 2 plus
    0.05 x station 1; stations of module 4 and beyond stay at 0."""
    params = PlantParams()
    plant = MorphingPlant(params)
    u = np.zeros(12)
    u[0] = u[1] = 10.0
    z = plant.advance(u, int(1.0 / plant.h))
    m = kinematic_matrix(params)
    assert z[2] == pytest.approx(0.15 * (z[1] - 0.0) + 0.05 * z[0], rel=0.05)
    assert np.all(np.abs(z[4:]) < 1e-9)
    assert m[2, 2] == pytest.approx(0.2)


@pytest.mark.medium
def test_ff_baseline_reproduces_the_papers_ff_row():
    """The credibility check of the plant: static FF at omega = 3 and 12 rad/s (model sensor).
    Paper W_b 2.505 / 5.600 mm, L_b 10.04 / 10.11 mm; measured 2.57 / 5.25 and 10.21 / 10.17.
    Tolerances: W_b +-25 %, L_b +-5 %."""
    from irtrack.closedloop.experiments.cases import run_case
    from irtrack.closedloop.experiments.scenario import Scenario

    for omega, w_paper, l_paper in ((3.0, 2.505, 10.0409), (12.0, 5.6, 10.1116)):
        fig, _ = run_case(Scenario(controller="ff", omega_rad_s=omega))
        assert abs(fig.W_b_mm - w_paper) <= 0.25 * w_paper
        assert abs(fig.L_b_mm - l_paper) <= 0.05 * l_paper


def test_feedforward_map_inverts_the_static_plant():
    """A static command from the FF map lands within 0.7 mm of the target (backlash half-width
    ~0.6 mm at the trailing edge decides the sign of the residual)."""
    params = PlantParams()
    k, c = fit_static_map(*static_sweep(params))
    ff = FeedForward(k, c)
    plant = MorphingPlant(params)
    u = np.zeros(12)
    u[2:4] = ff.command(np.array([3.0, 1.0]))
    z = plant.advance(u, int(1.0 / plant.h))
    assert np.all(np.abs(z[2:4] - [3.0, 1.0]) < 0.7)
