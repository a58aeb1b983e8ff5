"""irtrack-synth, the sensor TOML and the plant TOML under hostile input: each bad value is
one ConfigError / one line naming the file and key (never a ValueError from int('abc'), a
MemoryError or a hang), and an interrupted render leaves nothing."""

import os
import shutil
import signal
import subprocess

import pytest

from irtrack.records.errors import ConfigError
from synthetic_data import dataset
from synthetic_data.cli import main
from synthetic_data.plant import DEFAULT_TOML, PlantParams
from synthetic_data.sensor_model import SensorModel


@pytest.mark.parametrize("text, match", [
    ("bit_depth = 'abc'\n", "bit_depth: expected an integer >= 8 and <= 16, found 'abc'"),
    ("bit_depth = 12.5\n", "bit_depth: expected an integer"),
    ("led_intensity = 'x'\n", "led_intensity: expected a finite number"),
    ("led_intensity = nan\n", "led_intensity: .*found nan"),
    ("hot_pixel_dn = 5\n", r"hot_pixel_dn \(\[low, high\] DN\): expected 2 finite numbers"),
    ("hot_pixel_dn = ['a', 'b']\n", "hot_pixel_dn"),
    ("hot_pixel_dn = [50.0, 10.0]\n", "low <= high"),
    ("psf_sigma_px = nan\n", "psf_sigma_px"),
    ("exposure_s = inf\n", "exposure_s: expected a finite number > 0"),
    ("object_tile_px = '8'\n", "object_tile_px: expected an integer"),
    ("led_half_power_deg = 90.0\n", "led_half_power_deg: expected .*< 90"),
    ("object_threshold_dn = 'x'\n", "object_threshold_dn"),
    ("background_dn = true\n", "background_dn: .*found True"),
    ("object_guard_ring = 1\n", "object_guard_ring: expected true or false"),
    ("ghost_ratio = 2.0\n", "ghost_ratio: expected a finite number >= 0 and <= 1"),
    ("sensor = 5\n", "sensor must be a table"),
])
def test_bad_sensor_file_is_one_error_naming_file_and_key(tmp_path, text, match):
    path = tmp_path / "se.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        SensorModel.load(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


PLANT = DEFAULT_TOML.read_text()


@pytest.mark.parametrize("old, new, match", [
    ("rate_hz = 1500.0", "rate_hz = inf", r"rate_hz must be a finite number.*\[integration\]"),
    ("rate_hz = 1500.0", "rate_hz = 1e12", "rate_hz must be 1000 .* to 100000"),
    ("limit_deg = 30.0", "limit_deg = nan", r"servo_limit_deg .*\[servo\] limit_deg"),
    ("limit_deg = 30.0", "limit_deg = inf", "servo_limit_deg must be a finite number"),
    ("gain_mm_per_deg = 0.2", "gain_mm_per_deg = inf", "gain_mm_per_deg"),
    ("coupling = 0.2", "coupling = nan", "coupling must be a finite number"),
    ("width_deg = 6.0", "width_deg = nan", "backlash_width_deg"),
    ("natural_frequency_hz = 6.0", "natural_frequency_hz = '6'", "must be a number"),
])
def test_bad_plant_file_is_one_error_naming_file_and_key(tmp_path, old, new, match):
    path = tmp_path / "pl.toml"
    assert old in PLANT
    path.write_text(PLANT.replace(old, new, 1))
    with pytest.raises(ConfigError, match=match) as info:
        PlantParams.from_toml(path)
    assert str(path) in str(info.value) and "plant.toml" in str(info.value)


@pytest.mark.parametrize("argv, words", [
    (["--resolution", "100000x100000"], ["at most 8192 px a side"]),
    (["--cameras", "1000"], ["at most 64 cameras"]),
    (["--frames", "100000000"], ["at most 100000 frames"]),
    (["--frames", "abc"], ["invalid int value"]),
    (["--ghosts", "1e300"], ["--ghosts 1e+300", "0 to 1"]),
    (["--scenario", "wand", "--wand-offsets", "0,1,1e300"], ["within +-5000 mm"]),
    (["--scenario", "wand", "--ground-frames", "1000000000"], ["at most 100000 ground"]),
    (["--sensor", "{tmp}"], ["is a folder"]),
    (["--sensor", "{tmp}/se.toml"], ["bit_depth"]),
])
def test_bad_options_are_one_line_and_write_nothing(tmp_path, capsys, argv, words):
    (tmp_path / "se.toml").write_text("bit_depth = 'abc'\n")
    argv = [a.format(tmp=tmp_path) for a in argv]
    with pytest.raises(SystemExit) as info:
        main(["--out", str(tmp_path / "o"), "--quiet", *argv])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--help" in err
    assert all(w in err for w in words), err
    assert not (tmp_path / "o").exists()


def test_an_unwritable_out_folder_is_one_line(tmp_path, capsys, monkeypatch):
    def refuse(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(dataset.Path, "mkdir", refuse)
    with pytest.raises(SystemExit) as info:
        main(["--out", str(tmp_path / "o"), "--frames", "1", "--quiet",
              "--resolution", "256x256"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and len(err.strip().splitlines()) == 1
    assert "Permission denied" in err and "another --out" in err


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_or_sigterm_while_rendering_leaves_no_partial_folder(tmp_path, capsys,
                                                                    monkeypatch, signum, status):
    original = dataset._render_into

    def render_then_signal(folder, *args, **kwargs):
        (folder / "cam0").mkdir()
        signal.raise_signal(signum)  # to this thread: handled at once
        for _ in range(1000):  # the handler runs between bytecodes
            pass
        return original(folder, *args, **kwargs)

    monkeypatch.setattr(dataset, "_render_into", render_then_signal)
    assert main(["--out", str(tmp_path / "o"), "--frames", "1", "--quiet",
                 "--resolution", "256x256"]) == status
    assert "nothing was written" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_sigterm_to_the_console_script_exits_143_leaving_nothing(tmp_path):
    """A real process stopped by SIGTERM mid-render: exit 143, one line, no partial folder."""
    script = shutil.which("irtrack-synth") or os.path.join(
        os.path.dirname(os.sys.executable), "irtrack-synth")
    proc = subprocess.Popen([script, "--out", str(tmp_path / "o"), "--frames", "400",
                             "--resolution", "512x512"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    for _ in range(600):  # wait until the partial folder exists: rendering has begun
        if any(p.name.startswith(".o.partial") for p in tmp_path.iterdir()):
            break
        try:
            proc.wait(0.05)
            break
        except subprocess.TimeoutExpired:
            pass
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["irtrack-synth: terminated (SIGTERM); nothing was"
                                        " written"]
    assert not list(tmp_path.iterdir())
