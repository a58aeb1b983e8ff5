"""Per-servo backlash widths (PlantParams.backlash_widths_deg): same plant when all are equal,
each servo its own play otherwise, TOML form and its errors."""

import numpy as np
import pytest

from irtrack.records.errors import ConfigError
from synthetic_data.plant import MorphingPlant, PlantParams, hysteresis_sweep


def _trajectory(params: PlantParams) -> np.ndarray:
    plant = MorphingPlant(params)
    out = np.empty((600, 12))
    t = np.arange(600) / 60.0
    for k in range(600):
        u = np.zeros(12)
        u[2], u[3] = 20 * np.sin(3 * t[k]), 15 * np.cos(5 * t[k])
        out[k] = plant.advance(u, 25)
    return out


def test_equal_widths_are_the_single_width_plant_bit_for_bit():
    one = _trajectory(PlantParams(backlash_width_deg=6.0))
    each = _trajectory(PlantParams(backlash_width_deg=1.0, backlash_widths_deg=(6.0,) * 12))
    np.testing.assert_array_equal(one, each)


def test_each_servo_gets_its_own_play():
    """Servo 3 (station index 2) without play, servo 4 with 10 deg: the static loop of station
    4 opens by ~ 10 deg x 0.2 mm/deg = 2 mm (measured 2.00); station 3's gap is only what the
    coupled servo's play leaks through the 0.2 coupling and the skin (measured 0.35 mm)."""
    widths = [6.0] * 12
    widths[2], widths[3] = 0.0, 10.0
    _, up, _, down = hysteresis_sweep(PlantParams(backlash_widths_deg=tuple(widths)))
    gap = np.abs(up - down)[2:-2].mean(axis=0)  # inside the sweep, away from its turns
    assert gap[1] == pytest.approx(2.0, abs=0.3)
    assert gap[0] < 0.5 * gap[1]


def test_toml_widths_and_their_errors():
    p = PlantParams.from_dict({"backlash": {"widths_deg": [4] * 12}})
    assert p.backlash_per_servo_deg().tolist() == [4.0] * 12
    with pytest.raises(ConfigError, match="widths_deg must be a list of 12"):
        PlantParams.from_dict({"backlash": {"widths_deg": 4}})
    with pytest.raises(ConfigError, match="backlash_widths_deg must be 12 widths"):
        PlantParams.from_dict({"backlash": {"widths_deg": [4, 5]}})
