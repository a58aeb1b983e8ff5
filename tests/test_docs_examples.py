"""The file examples of docs/file_formats.md load with the project's own readers: the
scene of an object other than the wing, a two-camera rig, a plant override and a scenario."""

import re
from pathlib import Path

import numpy as np
import pytest

from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig
from synthetic_data.plant import PlantParams

DOC = Path(__file__).resolve().parents[1] / "docs" / "file_formats.md"


def example(kind: str, tmp_path: Path) -> Path:
    """The ```toml KIND block of the doc, written to a file."""
    (text,) = re.findall(rf"^```toml {kind}\n(.*?)^```", DOC.read_text(), re.S | re.M)
    path = tmp_path / f"{kind}.toml"
    path.write_text(text)
    return path


def test_the_bench_frame_scene_loads_with_its_body_frame(tmp_path):
    """Four rigid LEDs, F_B from three of them, no trailing-edge station (so no z)."""
    layout = MarkerLayout.load(example("scene", tmp_path))
    assert layout.names == ("origin", "x_arm", "y_arm", "mast")
    assert list(layout.body_frame_indices) == [0, 1, 2] and layout.n_stations == 0


def test_the_two_camera_rig_loads_and_both_cameras_see_the_origin(tmp_path):
    """The world origin projects within 1 px of each camera's principal point (640, 512):
    both look at it; the centres are 2000 mm apart (within 1 mm)."""
    rig = Rig.load(example("calibration", tmp_path))
    assert rig.names == ["left", "right"]
    uv = rig.project(np.zeros((1, 3)))
    assert np.abs(uv.reshape(2, 2) - [640.0, 512.0]).max() < 1.0
    centres = [cam.center_world_mm for cam in rig]
    assert np.linalg.norm(centres[0] - centres[1]) == pytest.approx(2000.0, abs=1.0)


def test_the_plant_override_changes_its_keys_and_keeps_the_defaults(tmp_path):
    plant, default = PlantParams.from_toml(example("plant", tmp_path)), PlantParams.from_toml()
    assert plant.servo_natural_frequency_hz == 4.0 and plant.backlash_width_deg == 9.0
    assert plant.servo_damping == default.servo_damping and plant.rate_hz == default.rate_hz


def test_the_scenario_loads_as_written(tmp_path):
    s = Scenario.from_toml(example("scenario", tmp_path))
    assert (s.controller, s.omega_rad_s, s.sensor, s.disturbed) == ("imndi", 6.0, "vision", True)
    assert s.faults == ("link-loss:0.1@8+2",) and s.total_s == 14.0
