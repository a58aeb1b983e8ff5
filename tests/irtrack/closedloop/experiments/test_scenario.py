"""The closed-loop scenario and its TOML form (irtrack.closedloop.experiments.scenario)."""

import math

import pytest

from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.records.errors import ConfigError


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


@pytest.mark.parametrize("field, value, words", [
    ("omega_rad_s", "3", ["omega_rad_s: expected a finite number > 0", "'3'"]),
    ("omega_rad_s", True, ["omega_rad_s", "found True"]),
    ("omega_rad_s", math.nan, ["omega_rad_s", "nan"]),
    ("omega_rad_s", math.inf, ["omega_rad_s", "inf"]),
    ("omega_rad_s", -3.0, ["omega_rad_s", "> 0"]),
    ("amplitude_mm", -4.0, ["amplitude_mm", "> 0"]),
    ("amplitude_mm", False, ["amplitude_mm", "found False"]),
    ("duration_s", -9.0, ["duration_s", "> 0"]),
    ("duration_s", "9", ["duration_s", "'9'"]),
    ("duration_s", math.inf, ["duration_s"]),
    ("settle_s", -1.0, ["settle_s", ">= 0"]),
    ("steady_min_s", math.nan, ["steady_min_s"]),
    ("steady_cycles", 2.5, ["steady_cycles: expected an integer"]),
    ("disturbance_on_s", -1.0, ["disturbance_on_s", ">= 0"]),
    ("disturbance_off_s", math.nan, ["disturbance_off_s", "inf = never"]),
    ("disturbance_off_s", "never", ["disturbance_off_s"]),
    ("disturbed", 1, ["disturbed: expected true or false"]),
    ("seed", True, ["seed: expected an integer"]),
    ("seed", -1, ["seed", ">= 0"]),
    ("setup_seed", 1.5, ["setup_seed"]),
    ("dark_at_s", -2.0, ["dark_at_s", ">= 0"]),
    ("render", "greyscale", ["render", "'greyscale'", "grayscale"]),
    ("frames", 3, ["frames: expected a string"]),
    ("calibration", 0, ["calibration: expected a string"]),
    ("faults", "led-dead@3", ["faults: expected a list"]),
])
def test_a_bad_field_is_a_config_error_naming_it(field, value, words):
    with pytest.raises(ConfigError) as exc:
        Scenario(**{field: value})
    message = str(exc.value)
    assert message.startswith("scenario: ") and "\n" not in message
    for word in words:
        assert word in message, message


def test_a_run_longer_than_an_hour_is_refused():
    with pytest.raises(ConfigError, match=r"make a \d+ s run; keep it <= 3600 s"):
        Scenario(omega_rad_s=0.001)


def test_numbers_are_stored_as_float_and_int():
    """TOML's 3 for omega is the float 3.0; a whole float for a seed is the int."""
    sc = Scenario(omega_rad_s=3, seed=2.0, setup_seed=None)
    assert type(sc.omega_rad_s) is float and type(sc.seed) is int


@pytest.mark.parametrize("text, words", [
    ("omega_rad_s = '3'\n", ["omega_rad_s: expected a finite number > 0"]),
    ("amplitude_mm = true\n", ["amplitude_mm", "found True"]),
    ("duration_s = -9.0\n", ["duration_s", "> 0"]),
    ("duration_s = nan\n", ["duration_s", "nan"]),
    ("omega_rad_s = inf\n", ["omega_rad_s", "inf"]),
    ("omgea = 3.0\n", ["unknown scenario key 'omgea'"]),
    ("duration_s = 7.0\n", ["duration_s 7 must cover settle_s 6"]),
    ("faults = ['nosuch@3']\n", ["nosuch"]),
])
def test_a_bad_toml_value_names_the_file_and_the_key(tmp_path, text, words):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        Scenario.from_toml(path)
    message = str(exc.value)
    assert message.startswith(f"{path}: ") and "\n" not in message, message
    for word in words:
        assert word in message, message
