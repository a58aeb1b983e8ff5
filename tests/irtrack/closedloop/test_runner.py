"""The closed loop through the cameras (irtrack.closedloop.runner, irtrack-run with vision).

Runs are short (omega 12 rad/s: 6 s settle + 1 s steady, about two reference
cycles) and use the 5-7 ms latency model, so that they repeat exactly.
"""

import json
import subprocess

import numpy as np
import pytest
import rerun as rr

from calibration.cli import main as calibrate_main
from irtrack.cli.run import main
from irtrack.closedloop.runner import run_vision_case
from irtrack.closedloop.scenario import Scenario
from irtrack.errors import ConfigError
from irtrack.recording import rerun_executable
from irtrack.rig import Rig
from synthetic_data.smartx_rig import default_rig

SHORT = ["--omega", "12", "--duration-s", "7", "--latency-model"]


def short_scenario(**changes) -> Scenario:
    base = dict(controller="imndi", omega_rad_s=12.0, duration_s=7.0, sensor="vision",
                latency_model=True)
    return Scenario(**{**base, **changes})


@pytest.fixture(scope="module")
def vision_run(tmp_path_factory):
    """One recorded vision run through the CLI: (json dict, rrd path)."""
    d = tmp_path_factory.mktemp("run")
    assert main([*SHORT, "--rrd", str(d / "run.rrd"), "--json", str(d / "run.json")]) == 0
    return json.loads((d / "run.json").read_text()), d / "run.rrd"


@pytest.mark.slow
def test_vision_loop_measures_within_the_budget(vision_run):
    """Vision z vs the plant's truth: measured 0.014 mm RMS (goal <= 0.05 mm); every
    marker labeled; tracking RMS measured 0.31 mm at omega 12 over this short run with
    the disturbance in its middle third (FF: ~2.3 mm undisturbed)."""
    doc, _ = vision_run
    for key in ("rtf", "latency_ms_p50", "latency_ms_p99", "measurement_rms_error_mm",
                "rms_mm", "W_b_mm", "L_b_mm", "rrd"):
        assert key in doc
    assert doc["measurement_rms_error_mm"] <= 0.05
    assert doc["labeled_fraction"] >= 0.999
    assert doc["rms_mm"] < 0.5
    assert doc["delay_ms"]["processing_p50"] == pytest.approx(6.0)  # the 5-7 ms model
    assert 0 < doc["delay_ms"]["age_at_control_mean"] < 20.0


@pytest.mark.slow
def test_recording_holds_every_stage(vision_run):
    _, rrd = vision_run
    rows: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(str(rrd)).stream().collect().stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    frames = 7 * 19  # a measured frame is logged once 10 camera frames have passed (~20 Hz)
    for cam in default_rig().names:
        assert rows[f"/world/cameras/{cam}"] == 2  # Pinhole + Transform3D
        assert rows[f"/world/cameras/{cam}/detections"] >= frames
        assert rows[f"/world/cameras/{cam}/reprojected"] >= frames
        assert rows[f"/world/cameras/{cam}/image"] >= 6  # about every 250th frame (1 Hz)
    for entity in ("/world/markers/labeled", "/world/markers/unlabeled",
                   "/world/wing/trailing_edge", "/world/wing/body_frame"):
        assert rows[entity] >= frames
    for series in ("z/ref/z3", "z/measured/z4", "z/true/z3", "servo/u3_deg", "rls/eps_z3_mm",
                   "latency/available_after_ms", "latency/age_at_control_ms"):
        assert rows[f"/series/{series}"] > 100
    exe = rerun_executable()
    if exe:
        done = subprocess.run([exe, "rrd", "verify", str(rrd)], capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 0, done.stderr[-500:]


@pytest.mark.slow
def test_a_camera_going_dark_does_not_stop_the_loop():
    """cam2 goes black at 6.2 s: the four others keep every marker (the default rig sees
    each LED in all five cameras); vision error stays at the 4-camera level."""
    scenario = short_scenario(dark_camera="cam2", dark_at_s=6.2)
    fig, vis, result, _ = run_vision_case(scenario)
    after = (result.frame_t_mid_s > 6.3) & np.isfinite(result.frame_processing_s)
    assert after.sum() > 30
    err = result.frame_z_measured_mm[after] - result.frame_z_true_mm[after]
    assert np.isfinite(err).all()
    assert np.sqrt(np.mean(err**2)) < 0.05
    assert np.isfinite(fig.rms_mm) and fig.rms_mm < 0.5


def test_run_vision_case_needs_the_vision_sensor():
    with pytest.raises(ConfigError, match="needs sensor 'vision'"):
        run_vision_case(short_scenario(sensor="model"))


@pytest.mark.slow
def test_run_on_a_demo_calibration_loses_at_most_ten_percent(tmp_path):
    """irtrack-calibrate --demo (500 wand frames here) instead of the true rig, omega 12,
    4 s steady, seeds 0 and 1: measured mean RMS 0.242 (calibrated) vs 0.246 mm (true),
    ratio 0.985 (goal: lose <= 10 %). A single short run is not enough: the closed
    loop amplifies 1e-3 mm measurement differences into +-10 % of RMS on one seed."""
    cal = tmp_path / "cal.toml"
    assert calibrate_main(["--demo", "--demo-frames", "500", "-o", str(cal), "-q"]) == 0
    assert len(Rig.load(cal)) == 5
    true_rms, cal_rms = [], []
    for seed in (0, 1):
        true_fig, *_ = run_vision_case(short_scenario(duration_s=10.0, seed=seed))
        cal_fig, vis, *_ = run_vision_case(short_scenario(duration_s=10.0, seed=seed,
                                                          calibration=str(cal)))
        assert vis.measurement_rms_error_mm <= 0.05
        true_rms.append(true_fig.rms_mm)
        cal_rms.append(cal_fig.rms_mm)
    assert np.mean(cal_rms) <= 1.10 * np.mean(true_rms)
