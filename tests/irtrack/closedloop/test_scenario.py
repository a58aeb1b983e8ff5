"""The closed-loop scenario and its TOML form (irtrack.closedloop.scenario)."""

import math

import pytest

from irtrack.closedloop.scenario import Scenario
from irtrack.errors import ConfigError


def test_scenario_toml_typo_names_the_key(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('controller = "ff"\nomgea_rad_s = 3.0\n')
    with pytest.raises(ConfigError, match="omgea_rad_s"):
        Scenario.from_toml(path)
    with pytest.raises(ConfigError, match="unknown controller 'fff'"):
        Scenario(controller="fff")


def test_scenario_toml_missing_or_broken_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="scenario file .* does not exist"):
        Scenario.from_toml(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("controller = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        Scenario.from_toml(bad)


def test_scenario_toml_overrides_and_total_length(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('controller = "ff"\nomega_rad_s = 12.0\n')
    sc = Scenario.from_toml(path, seed=4)
    assert (sc.controller, sc.omega_rad_s, sc.seed) == ("ff", 12.0, 4)
    assert sc.total_s == pytest.approx(6.0 + 4.0)  # 4 cycles (2.1 s) < steady_min_s
    assert Scenario(omega_rad_s=3.0).total_s == pytest.approx(6.0 + 8 * math.pi / 3)
    assert Scenario(duration_s=9.0).total_s == 9.0
