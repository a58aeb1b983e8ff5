"""The closed loop through the cameras (irtrack.closedloop.experiments.runner, irtrack-run with
vision).

Runs are short (omega 12 rad/s: 6 s settle + 1 s steady, about two reference
cycles), on irtrack's own calibration from a short wand session (300 frames, made once
per module in a temporary folder) and the default 5-7 ms latency model.
"""

import json
import subprocess

import numpy as np
import pytest
import rerun as rr

from irtrack.cli.run import main
from irtrack.closedloop.experiments.runner import run_vision_case
from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.closedloop.sim import self_calibration
from irtrack.io.recording import rerun_executable
from irtrack.records.errors import ConfigError
from synthetic_data.smartx_rig import default_rig

SHORT = ["--omega", "12", "--duration-s", "7", "--latency-model"]
SHORT_SESSION = self_calibration.WandSession(wand_frames=300, ground_frames=4)


def short_scenario(**changes) -> Scenario:
    base = dict(controller="imndi", omega_rad_s=12.0, duration_s=7.0, sensor="vision")
    return Scenario(**{**base, **changes})


@pytest.fixture(scope="module", autouse=True)
def short_wand_session(tmp_path_factory):
    """irtrack's own calibration from 300 wand frames, kept in a temporary folder."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(self_calibration, "DEFAULT_SESSION", SHORT_SESSION)
        mp.setenv("IRTRACK_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.fixture(scope="module")
def vision_run(tmp_path_factory):
    """One recorded vision run through the CLI: (json dict, rrd path)."""
    d = tmp_path_factory.mktemp("run")
    assert main([*SHORT, "--rrd", str(d / "run.rrd"), "--json", str(d / "run.json")]) == 0
    return json.loads((d / "run.json").read_text()), d / "run.rrd"


@pytest.mark.slow
def test_vision_loop_measures_within_the_budget(vision_run):
    """Vision z vs the plant's truth, on irtrack's own calibration with the LEDs glued
    0.3 mm off the nominal layout and the baseline captured before the run: measured
    0.014 mm RMS (goal <= 0.05 mm); every marker labeled; tracking RMS measured 0.19 mm at
    omega 12 over this short run with the disturbance in its middle third (FF: ~2.3 mm
    undisturbed); the modelled processing spans the paper's 5-7 ms."""
    doc, _ = vision_run
    for key in ("rtf", "latency_ms_p50", "latency_ms_p99", "measurement_rms_error_mm",
                "rms_mm", "W_b_mm", "L_b_mm", "rrd"):
        assert key in doc
    cal = doc["calibration"]
    assert cal["source"] == "wand frames" and cal["path"].endswith(".toml")
    assert 0 < cal["mean_wand_error_mm"] < 0.05 and 0 < cal["reprojection_mean_px"] < 0.05
    assert doc["latency_model"].startswith("paper")
    assert doc["measurement_rms_error_mm"] <= 0.05
    assert doc["labeled_fraction"] >= 0.999
    assert doc["rms_mm"] < 0.5
    assert 5.5 < doc["delay_ms"]["processing_p50"] < 6.5  # the 5-7 ms model
    assert 6.8 < doc["delay_ms"]["processing_p99"] <= 7.0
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
        assert rows[f"/world/cameras/{cam}/image"] >= 60  # about every 25th frame (~10 Hz)
    for entity in ("/world/markers/labeled", "/world/markers/unlabeled",
                   "/world/wing/trailing_edge", "/world/wing/body_frame"):
        assert rows[entity] >= frames
    for series in ("z3/reference", "z4/measured", "z3/true", "servo/u3", "rls/eps_z3",
                   "latency/available_after", "latency/age_at_control"):
        assert rows[f"/series/{series}"] > 100
    assert rows["/description"] == 1 and rows["/phases/controller"] >= 2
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
def test_own_calibration_loses_at_most_ten_percent_against_the_true_rig():
    """irtrack's own calibration (300 wand frames here) instead of the true rig, omega 12,
    4 s steady, seeds 0 and 1: measured mean RMS 0.247 (own) vs 0.248 mm (true rig), ratio
    0.99 (goal: lose <= 10 %). A single short run is not enough: the closed loop amplifies
    1e-3 mm measurement differences into +-10 % of RMS on one seed."""
    true_rms, own_rms = [], []
    for seed in (0, 1):
        true_fig, *_ = run_vision_case(short_scenario(duration_s=10.0, seed=seed,
                                                      calibration="true"))
        own_fig, vis, *_ = run_vision_case(short_scenario(duration_s=10.0, seed=seed))
        assert vis.calibration["source"] == "wand frames"
        assert vis.measurement_rms_error_mm <= 0.05
        true_rms.append(true_fig.rms_mm)
        own_rms.append(own_fig.rms_mm)
    assert np.mean(own_rms) <= 1.10 * np.mean(true_rms)
